# A small preset that trains the full model on the built-in synthetic world on a laptop CPU.
# Same networks and losses as the paper, smaller images, clips, widths and batch.
base: paper.yaml
model:
  encoder_channels: [16, 32, 64, 128, 128, 128]
data:
  kind: synthetic
  height: 64
  width: 192
  seq_len: 9
  num_workers: 1
optim:
  batch_size: 2
  max_steps: 2000
  lr: 2.0e-4
  lr_step: 1000
train:
  log_every: 10
  ckpt_every: 200
  val_every: 200
  image_every: 200
