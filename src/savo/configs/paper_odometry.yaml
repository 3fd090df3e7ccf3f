# The paper's settings on KITTI odometry (Table 2, Table 4): sequences 00-08 train, 09-10 held out.
# Set data.root=/path/to/kitti_odometry (the folder holding sequences/ and poses/).
base: paper.yaml
data:
  kind: kitti_odometry
  camera: image_2
