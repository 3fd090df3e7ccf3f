# A short CPU run on real KITTI odometry: the CPU preset's networks, image size, clips and
# optimiser (cpu.yaml) on data.root=/path/to/kitti_odometry (the folder holding sequences/
# and, optionally, poses/). The grey left camera (image_0, replicated to 3 channels) is what
# every KITTI odometry download has; data.camera=image_2 takes the colour one.
# Default split: sequences 00-08 train, 09-10 validate, of those present under data.root
# (validation is off when none of 09-10 is there; poses/NN.txt, when present, add the
# validation pose errors t_err / r_err_deg). Pick others with data.train_sequences=[07]
# data.val_sequences=[06]. It stops after train.max_minutes (10) or optim.max_steps.
#   savo check-data --config kitti_odometry_cpu data.root=/data/kitti_odometry
#   savo train --config kitti_odometry_cpu data.root=/data/kitti_odometry --out runs/kitti_cpu
base: cpu.yaml
data:
  kind: kitti_odometry
  camera: image_0
loss:
  # The CPU preset's no-sideslip prior is off here: it was measured on the synthetic world,
  # whose camera follows its path's tangent; KITTI's camera sits ahead of the rear axle, so
  # in turns its true steps lie a few degrees off the chord (savo.losses.no_slip).
  lambda_slip: 0.0
train:
  max_minutes: 10
