# The paper's model (codes, LSTM, trajectory consistency, explainability mask) sized for a
# 2-core CPU on the built-in synthetic world; what `savo demo` trains. Each change from
# paper.yaml has its one-line reason below; the measurements behind them are in
# docs/deviations.md (the CPU preset's section) and docs/experiments/rounds.md.
# The demo stops training at its time budget (train.max_minutes); max_steps is a cap.
base: paper.yaml
model:
  use_gan: false  # within a CPU budget the GAN costs more steps than it gives back (model.use_gan=true adds it)
  encoder_channels: [16, 32, 32, 64, 64, 64]  # narrow networks: more steps in the budget
  code_dim: 64
  lstm_hidden: 64
  pose_norm: none  # no BatchNorm in the motion networks: a clip's pose must not depend on its batch
  flow_norm: none
  pose_uses_flow: true  # the pair's flow is direct evidence of the motion
  pose_rotation_gain: 5.0  # the rotation learns faster than the translation
  min_depth: 0.01  # monocular training keeps the scale it starts with: leave room for near objects
  depth_init: 0.2  # ... while the untrained depth stays where the 0.1-100 range starts it
loss:
  lambda_smo: 0.001  # the smoothness is on mean-normalised disparity (monodepth2's form and weight)
  tc_spans: [2]  # 3-frame clips: the only span that fits
  tc_window: 2
  tc_warmup_steps: 300  # at full weight from step 0, TC pulls the untrained motion towards zero
  lambda_ap_span: 0.35  # frame i warped into i+2: twice one frame's motion in the image
  ssim_window: 5  # the paper's 10 at 128x416, scaled to 64x192
  lambda_accel: 0.1  # a smooth-motion prior: a car's speed changes little from frame to frame
  lambda_slip: 0.1  # a no-sideslip prior for a camera on a car (0 for a hand-held or drone camera)
data:
  kind: synthetic
  flow_method: dis  # at 64 px height Farneback's pyramid has two levels and misses large motions
  height: 64
  width: 192
  seq_len: 3  # short clips: more steps in the budget
  num_workers: 1
optim:
  batch_size: 2
  max_steps: 3000
  lr: 1.0e-3  # at 1e-4 a CPU budget's few hundred steps barely move the depth
  lr_step: 1000
  decoupled_weight_decay: true  # AdamW: coupled decay drives the small pose-head weights to zero
  anneal_fraction: 0.25  # a budgeted run should not end at the full learning rate
train:
  amp: auto  # bf16 where the CPU or GPU runs it faster (geometry stays float32), else float32
  channels_last: true
  log_every: 10
  ckpt_every: 100
  val_every: 100
  val_batches: 4
  image_every: 100
