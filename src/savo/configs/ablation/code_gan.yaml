# Ablation row "Baseline+code+GAN" of Tables 3-4.
base: ../paper.yaml
model:
  use_code: true
  use_lstm: false
  use_gan: true
  use_tc: false
