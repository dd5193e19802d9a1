# @package _global_
# CPU variant of experiment=triposr_tuned: model/triposr_tiny.yaml from random init on the
# embedded-default data with the CPU RGB-only objective. Not the paper's fine-tuning: there are no
# tiny official weights, and the paper's lr 1e-6 cannot train from scratch, so the learning rate
# and step budget are ours.
defaults:
  - override /model: triposr_tiny
  - override /loss: cpu_no_embedding
  - override /stage2: none    # TripoSR is NeRF only (no DMTet stage)
experiment_name: triposr_tuned_tiny
optim:
  lr: 2.0e-3                # ours (CPU, from scratch)
