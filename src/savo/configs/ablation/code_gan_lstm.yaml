# Ablation row "Baseline+code+GAN+LSTM" of Tables 3-4.
base: ../paper.yaml
model:
  use_code: true
  use_lstm: true
  use_gan: true
  use_tc: false
