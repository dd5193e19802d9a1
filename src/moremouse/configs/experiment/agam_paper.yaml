# @package _global_
# AGAM at paper scale: the MAMMAL body, a 512² UV layout with one StyleUNet per map, trained on the
# real 6-view markerless_mouse_1 capture at 1152x1024 (paper: "800 frames ... uniformly sampled from
# the first 8000 frames", "Avatar training takes 400k steps"). Needs a capture folder in the
# documented layout with per-frame Ψ (avatar_data.root=...) and a GPU.
defaults:
  - /avatar: paper
  - override /stage2: none
  - override /body: mammal
  - override /trainer: gpu
experiment_name: agam_paper
system: agam
avatar_data:
  root: null                     # required: the real capture folder (no synthetic capture at paper scale)
  synthetic: null
  frame_range: [0, 8000]         # paper: the first 8000 frames
  num_frames: 800                # paper: 800 frames sampled uniformly
  holdout_frames: 0.0            # our reading of the paper (it names no held-out frame or view): all 800 frames and 6 views train
  holdout_cameras: []
  views_per_step: 6              # ours: every view of the frame per step
  val_frames: 2
  eval_frames: null
  lpips_trunk: null
  num_workers: 4
  seed: 0
optim:
  lr: 5.0e-4                     # ours (the paper gives no avatar learning rate)
  weight_decay: 0.0
  betas: [0.9, 0.99]
  warmup_steps: 1000
  total_steps: null
  min_lr_ratio: 0.05
trainer:
  max_steps: 400000              # paper: 400k steps
  val_check_interval: 5000
  check_val_every_n_epoch: null
  precision: 32-true             # ours: the splatter and LBS in float32
  log_every_n_steps: 100
checkpoint:
  every_n_steps: 5000
