# @package _global_
# Ablation "w/o embedding": no embedding channels in the field and no embedding term in the loss;
# everything else as experiment=full.
defaults:
  - override /loss: cpu_no_embedding
experiment_name: no_embedding
model:
  field:
    embedding_channels: 0
