# The CPU objective (loss/cpu.yaml) for the "w/o embedding" ablation: RGB-only MSE.
defaults:
  - cpu
  - _self_

terms:
  mse:
    channels: [rgb]
