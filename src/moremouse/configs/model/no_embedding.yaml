# Paper ablation "w/o embedding": paper.yaml with RGB-only features.
defaults:
  - paper
  - _self_
field:
  embedding_channels: 0
