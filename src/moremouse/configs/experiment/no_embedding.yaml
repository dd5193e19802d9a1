# @package _global_
# Ablation "w/o embedding": no embedding channels in the field and no embedding term in the loss.
defaults:
  - override /loss: no_embedding
experiment_name: no_embedding
loss:
  terms:
    lpips:
      weight: 0.0   # see experiment/full.yaml
    mask_bce:
      weight: 3.0   # see experiment/full.yaml
model:
  field:
    embedding_channels: 0
