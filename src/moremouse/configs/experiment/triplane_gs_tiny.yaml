# @package _global_
# Triplane-Gaussian analogue trained from scratch on the embedded default (procedural mouse, CPU):
# model/triplane_gs_tiny.yaml with the CPU objective of experiment=full (loss/cpu.yaml), Gaussian
# splatting instead of NeRF, one stage (Triplane-Gaussian has no explicit-mesh stage). Scored by the
# final evaluation like MoReMouse; a checkpoint loads as the `moremouse` method for the comparison:
#   moremouse-eval ... methods: {triplane_gs_tiny: {name: moremouse, ckpt_path: RUN/checkpoints/last.ckpt,
#                                                    label: "Triplane-GS (tiny)"}}
defaults:
  - override /model: triplane_gs_tiny
  - override /loss: cpu
  - override /stage2: none
experiment_name: triplane_gs_tiny
optim:
  lr: 2.0e-3             # ours, not screened (from scratch; the paper's 1e-6 fine-tunes a pretrained model):
                         # half of optim/tiny.yaml's 4e-3, since every step also moves the Gaussians' positions
