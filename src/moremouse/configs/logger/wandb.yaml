# Weights & Biases. offline by default so it works without a login; `wandb sync` uploads later.
csv:
  name: csv
  save_dir: ${paths.output_dir}
wandb:
  name: wandb
  project: moremouse
  save_dir: ${paths.output_dir}
  offline: true
