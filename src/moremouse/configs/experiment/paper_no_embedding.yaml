# @package _global_
# Paper-scale ablation without the geodesic embedding channels.
defaults:
  - paper_full
  - override /loss: no_embedding
experiment_name: paper_no_embedding
model:
  field:
    embedding_channels: 0
