# A small preset that trains the paper's model (codes, LSTM, trajectory consistency,
# explainability mask) on the built-in synthetic world on a 2-core laptop CPU; what
# `savo demo` uses. Same networks and losses as the paper, with smaller images, clips,
# widths and batch, and these changes (measured on the synthetic world, see the trainer's
# report in docs/deviations.md):
# - lr 1e-3 (paper 1e-4): at 1e-4 a few hundred steps barely move the depth;
# - lambda_smo 1e-3 (paper 0.1): the smoothness term is on mean-normalised disparity
#   (monodepth2's form, whose weight is 1e-3); at 0.1 it holds the depth flat for the
#   first ~700 steps, at 1e-3 depth structure appears after ~200;
# - clips of 3 frames with TC span 2 (paper: 15 frames, spans 2/4/8): in the same wall time
#   they train 1.7x the steps of 5-frame clips with spans 2 and 4, and in side-by-side runs
#   had the better depth on both seeds and the better snippet ATE in 3 of 4 cells
#   (docs/deviations.md, "Fifteenth round"); part of the gain is that more runs now pass
#   step 1000, where lr_step halves the rate (without it, optim.lr_step=3000, far worse);
# - an SSIM window of 5 (loss.ssim_window; paper 10 at 128x416, which at 64x192 covers what
#   21x21 would at the paper's size) and a smooth-motion prior (loss.lambda_accel=0.05, now 0.1,
#   ramped in over 300 steps): beside the 3-frame preset, on seeds 0 and 1 at 3000 steps,
#   each had the better snippet ATE on sequence 06 on both seeds, and the two together
#   the best depth and step spread (docs/deviations.md, "Sixteenth round");
# - no GAN (model.use_gan=false; `model.use_gan=true` adds it back): within a 10-minute
#   budget the runs without it had the better snippet ATE and depth on every seed measured,
#   also at nearly equal steps (docs/deviations.md, "The GAN");
# and, so that rotation and translation are learned within a laptop budget (measured A/Bs in
# docs/deviations.md, "Learning odometry"):
# - no BatchNorm in the motion networks (PoseMaskNet, FlowEncoder);
# - PoseMaskNet also reads the pair's optical flow;
# - trajectory consistency ramps up over the first 300 steps;
# - AdamW (decoupled weight decay) for the generator;
# - the rotation outputs at 5x the translation's scale (model.pose_rotation_gain);
# - bf16 autocast with channels-last memory where the CPU (or GPU) runs bf16 faster
#   (train.amp=auto; fp32 elsewhere), with every geometry step kept in float32;
# - the last quarter of the budget anneals the learning rates (optim.anneal_fraction);
# - depth range 0.01-100 with the untrained depth still at 0.2 (model.min_depth,
#   model.depth_init): monocular training keeps the scale it starts with, and from the
#   sigmoid's midpoint (0.2 of 0.1-100) nothing nearer than half the typical scene depth
#   could be predicted; the near cars and walls that pin the sideways translation were
#   clamped, and the translation leant 1.5-2 degrees;
# - the appearance loss also on the long pairs of the TC spans, frame i warped into frame
#   i+2 (and i+4 with 5-frame clips) with the composed consecutive poses, at the finest scale
#   (loss.lambda_ap_span=0.35): one frame's yaw moves the image by about 0.6 px at 64x192,
#   four frames' by four times that; 0.35 had a better snippet ATE and depth than 0.75
#   in all four same-hour pairs measured (seeds 0-3).
# - DIS optical flow in place of Farneback (data.flow_method=dis): OpenCV stops Farneback's
#   pyramid above 32 px, so at 64 px height it has two levels and underestimates the
#   5-35 px motions of near pixels (end-point error 5.6 px on pixels moving over 5 px,
#   DIS 2.2 px); with DIS the steps' length spread and the rotation error fell on both
#   seeds measured, with fewer steps.
# - a no-sideslip prior (loss.lambda_slip=0.1, savo.losses.no_slip): a car's step is the chord
#   of its turn, which removes the 0.2-0.8 degree sideways lean of the steps on straight road;
#   at 2000 steps on four worlds the snippet ATE was better in 7 of 8 cells and the depth level
#   (docs/deviations.md, "Twenty-fifth round"); the whole-drive t_err was worse in 6 of 8.
#   It assumes a camera on a car: set loss.lambda_slip=0 for a hand-held or drone camera.
# - the smooth-motion prior at 0.1 (0.05 before the no-sideslip prior): with the prior holding
#   the steps' direction, at 2000 steps on four worlds 0.1 had the better snippet ATE in 6 of
#   8 cells, was below constant velocity in all 8 (0.05: 6), with depth within 0.004 and the
#   rotation level (docs/deviations.md, "Twenty-eighth round").
# The demo stops training at its time budget (train.max_minutes); max_steps is a cap.
base: paper.yaml
model:
  use_gan: false
  encoder_channels: [16, 32, 32, 64, 64, 64]
  code_dim: 64
  lstm_hidden: 64
  pose_norm: none
  flow_norm: none
  pose_uses_flow: true
  pose_rotation_gain: 5.0
  min_depth: 0.01
  depth_init: 0.2
loss:
  lambda_smo: 0.001
  tc_spans: [2]
  tc_window: 2
  tc_warmup_steps: 300
  lambda_ap_span: 0.35
  ssim_window: 5
  lambda_accel: 0.1
  lambda_slip: 0.1
data:
  kind: synthetic
  flow_method: dis
  height: 64
  width: 192
  seq_len: 3
  num_workers: 1
optim:
  batch_size: 2
  max_steps: 3000
  lr: 1.0e-3
  lr_step: 1000
  decoupled_weight_decay: true
  anneal_fraction: 0.25
train:
  amp: auto
  channels_last: true
  log_every: 10
  ckpt_every: 100
  val_every: 100
  val_batches: 4
  image_every: 100
