# Ablation row "Baseline+code+LSTM" of Tables 3-4.
base: ../paper.yaml
model:
  use_code: true
  use_lstm: true
  use_gan: false
  use_tc: false
