# The paper's settings (Sec. 4.1): 128x416, LSTM length 15, code size 128,
# alpha 0.85, lambdas 0.75/0.1/0.14/0.01, Adam(0.9, 0.99) lr 1e-4 halved every 15k,
# batch 4, weight decay 3e-4, 100k iterations; depth trained on the KITTI raw Eigen split.
# Set data.root=/path/to/kitti_raw on the command line.
# This is the paper's literal form. savo's measured changes for learning odometry (see
# docs/deviations.md, the CPU preset's section; on in configs/cpu.yaml) are one override away:
#   model.pose_norm=none model.flow_norm=none model.pose_uses_flow=true
#   loss.tc_warmup_steps=300 optim.decoupled_weight_decay=true
#   model.pose_rotation_gain=5 optim.anneal_fraction=0.25
#   model.min_depth=0.01 model.depth_init=0.2 loss.lambda_ap_span=0.35
#   train.amp=auto train.channels_last=true   (bf16 where the CPU / GPU runs it faster)
# and the CPU preset's own (configs/cpu.yaml): model.use_gan=false data.flow_method=dis
#   data.seq_len=3 loss.ssim_window=5 loss.lambda_accel=0.1 loss.lambda_slip=0.1
model:
  use_code: true
  use_lstm: true
  use_gan: true
  use_tc: true
  use_mask: true
  code_dim: 128
loss:
  lambda_ap: 0.75
  lambda_smo: 0.1
  lambda_tc: 0.14
  lambda_gan: 0.01
  alpha_ssim: 0.85
  ssim_window: 10
  tc_spans: [2, 4, 8]
  tc_window: 8
data:
  kind: kitti_raw
  height: 128
  width: 416
  seq_len: 15
  augment: true
optim:
  lr: 1.0e-4
  beta1: 0.9
  beta2: 0.99
  weight_decay: 3.0e-4
  lr_step: 15000
  lr_gamma: 0.5
  batch_size: 4
  max_steps: 100000
