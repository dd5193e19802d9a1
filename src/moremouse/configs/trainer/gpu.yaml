# One GPU, bf16 mixed precision (paper runs).
defaults:
  - default
accelerator: gpu
devices: 1
precision: bf16-mixed
