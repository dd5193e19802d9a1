# @package _global_
# Paper-scale MoReMouse (stage 1, NeRF): dinov2-base 378², triplane 3×64×64×512 → 3×80×128×128,
# 12 layers, 12000 dense-view scenes of 64 views at 800², the paper's losses, learning rate, warm-up
# and cosine schedule, DDP on GPUs. Not from the paper (ours, marked below): AdamW weight decay and
# betas, gradient clipping, bf16 mixed precision.
#   moremouse-train experiment=paper_full trainer.devices=8 model.encoder.pretrained=/path/to/dinov2-base
# (several nodes: add trainer.num_nodes=N and launch with a Hydra launcher such as submitit,
#  `-m hydra/launcher=submitit_slurm`, one task per GPU).
defaults:
  - override /model: paper
  - override /data: paper
  - override /optim: paper
  - override /trainer: ddp
  - override /stage2: paper
  - override /body: mammal
experiment_name: paper_full
trainer:
  max_epochs: 60            # NeRF stage: 60 epochs (paper)
  max_steps: -1
  val_check_interval: 1.0
  check_val_every_n_epoch: 1
  gradient_clip_val: 1.0    # ours (the paper gives none; trainer/default.yaml)
  precision: bf16-mixed     # ours (the paper does not say; trainer/ddp.yaml)
optim:
  weight_decay: 0.05        # ours: the paper names AdamW but no weight decay (optim/paper.yaml)
  betas: [0.9, 0.95]        # ours: the paper gives no betas (optim/paper.yaml)
checkpoint:
  every_n_steps: 2000
eval:
  hull_resolution: 128
