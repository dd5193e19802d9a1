# "Ours w/o embedding" ablation: the paper objective with RGB-only MSE.
defaults:
  - paper
  - _self_

terms:
  mse:
    channels: [rgb]
