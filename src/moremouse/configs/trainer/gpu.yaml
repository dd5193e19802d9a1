# One GPU, bf16 mixed precision (for paper-scale runs; the precision itself is ours, the paper does not say).
defaults:
  - default
accelerator: gpu
devices: 1
precision: bf16-mixed
