# @package _global_
# MoReMouse with geodesic surface embeddings as extra colour channels (the paper's full model).
# On its own this trains the embedded default (procedural mouse, tiny model, CPU, minutes) with the
# CPU objective (loss/cpu.yaml: the paper's terms without LPIPS, whose weights cannot be downloaded
# here, λ_mask 3.0 and a D-SSIM term). Paper scale: experiment=paper_full.
defaults:
  - override /loss: cpu
experiment_name: full
model:
  field:
    embedding_channels: 3
