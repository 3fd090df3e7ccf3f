# Cityscapes pre-training of the paper's CS+K rows; fine-tune on KITTI with
#   savo train --config paper --init RUN/checkpoints/last.pt ...
base: paper.yaml
data:
  kind: cityscapes
