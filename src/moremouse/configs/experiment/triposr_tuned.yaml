# @package _global_
# The paper's "TripoSR-Tuned" baseline: TripoSR (model/triposr.yaml) fine-tuned on the mouse
# dense-view data "for 120 epochs with a learning rate of 1e-6" (paper, Comparison with Finetuned
# TripoSR). The paper gives nothing else for it; the rest is ours: MoReMouse's paper data, RGB-only
# paper objective (TripoSR decodes no embedding), optimizer, schedule, DDP and precision settings.
#   moremouse-train experiment=triposr_tuned model.pretrained_triposr=DIR trainer.devices=8 \
#       loss.terms.lpips.trunk=/models/alexnet-owt-7be5be79.pth
# DIR: `huggingface-cli download stabilityai/TripoSR --local-dir DIR` (without it: random init).
defaults:
  - override /model: triposr
  - override /data: paper
  - override /optim: paper
  - override /trainer: ddp
  - override /loss: no_embedding
  - override /body: mammal
  - override /stage2: none    # TripoSR is NeRF only (no DMTet stage)
experiment_name: triposr_tuned
trainer:
  max_epochs: 120           # paper
  max_steps: -1
  val_check_interval: 1.0
  check_val_every_n_epoch: 1
  gradient_clip_val: 1.0    # ours
  precision: bf16-mixed     # ours
optim:
  lr: 1.0e-6                # paper
  weight_decay: 0.05        # ours (optim/paper.yaml)
  betas: [0.9, 0.95]        # ours
checkpoint:
  every_n_steps: 2000
eval:
  hull_resolution: 128
