# Ablation row "Baseline (single-view DepthNet, no code, LSTM, GAN or TC)" of Tables 3-4.
base: ../paper.yaml
model:
  use_code: false
  use_lstm: false
  use_gan: false
  use_tc: false
