# @package _global_
# The paper's Triplane-GS-Tuned (supplementary, "More Experimental Results"): Triplane-GS fine-tuned
# on the mouse dataset "for 200 epochs using a learning rate of 1e-6". Here: the in-framework
# Triplane-Gaussian analogue (model/triplane_gs.yaml) at paper data scale on GPUs (DDP), one stage.
# The paper fine-tunes the released Triplane-Gaussian checkpoint; this analogue's architecture differs
# from it (no Snowflake upsampler, PointNet point encoder or SH colours) and no state-dict mapping
# exists, so it starts from DINOv2 and random init: at lr 1e-6 that trains very slowly; for a
# from-scratch run raise optim.lr (e.g. the paper's MoReMouse 1e-5).
# Loss: the MoReMouse objective (loss/paper.yaml, the default; the paper does not say which objective its
# fine-tuning used).
#   moremouse-train experiment=triplane_gs_tuned trainer.devices=8 model.encoder.pretrained=/path/to/dinov2-base
defaults:
  - override /model: triplane_gs
  - override /data: paper
  - override /optim: paper
  - override /trainer: ddp
  - override /stage2: none
  - override /body: mammal
experiment_name: triplane_gs_tuned
trainer:
  max_epochs: 200           # paper (Triplane-GS-Tuned)
  max_steps: -1
  val_check_interval: 1.0
  check_val_every_n_epoch: 1
  gradient_clip_val: 1.0    # ours (trainer/default.yaml)
  precision: bf16-mixed     # ours (the splatting runs in float32)
optim:
  lr: 1.0e-6                # paper (Triplane-GS-Tuned)
  weight_decay: 0.05        # ours (optim/paper.yaml)
  betas: [0.9, 0.95]        # ours (optim/paper.yaml)
checkpoint:
  every_n_steps: 2000
eval:
  hull_resolution: 128
