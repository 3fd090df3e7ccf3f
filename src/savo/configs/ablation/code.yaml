# Ablation row "Baseline+code" of Tables 3-4.
base: ../paper.yaml
model:
  use_code: true
  use_lstm: false
  use_gan: false
  use_tc: false
