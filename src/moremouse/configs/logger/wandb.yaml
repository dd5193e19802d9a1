# Weights & Biases. offline by default so it works without a login; `wandb sync` uploads later.
csv:
  name: csv
wandb:
  name: wandb
  project: moremouse
  offline: true
