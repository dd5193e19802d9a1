# @package _global_
# AGAM on the real markerless_mouse_1 frame 0 (issue #13 §3): trained on 5 of the 6 views, the camera
# `holdout_camera` is scored (PSNR / SSIM on the mask's bounding box, mask IoU) and never trained on.
# The capture (6 undistorted tiles, fit-derived masks, the Ψ fitted to the frame's MAMMAL mesh) is made
# first with `python -m moremouse.capture.real_pose ${paths.data_dir}/capture-real-frame0-160x142 --size 160x142`
# (benchmarks/agam_real_frame0.py does it and runs all six held-out views). Sizes and schedule are ours
# (CPU minutes); the paper trains on 800 frames for 400k steps (experiment=agam_paper).
defaults:
  - /avatar: tiny
  - override /body: mammal
  - override /stage2: none       # one training stage (no DMTet)
experiment_name: agam_real_frame0
system: agam
holdout_camera: 0                # camera scored and never trained on: index 0-5 (= DANNCE Camera1-6) or name
body:
  texture_path: real             # MAMMAL's UVs with the texture baked from real frames (body/texture.py)
avatar:
  init_texture: real             # colour maps start from the real UV texture at each Gaussian's UV
  background: [0.0, 0.0, 0.0]    # real frames: background removed with the masks (black behind both)
  init_size: knn                 # ours: surfel size from the 3-nearest-neighbour spacing (MAMMAL's atlas is uneven)
  init_scale: 0.5                # ours: half that spacing
  init_thickness: 0.2            # ours
  supersample: 2                 # ours: box-filter antialias
  loss:
    mask: 1.0                    # ours (non-paper): dark fur on a black background leaves the opacity unconstrained by RGB
avatar_data:
  root: ${paths.data_dir}/capture-real-frame0-160x142   # 1/4 of the 640x569 tiles (ours: CPU time)
  synthetic: null
  frame_range: null
  num_frames: null
  holdout_frames: 0.0            # one frame: nothing held out in time
  holdout_cameras: ["${holdout_camera}"]
  views_per_step: 2              # ours: training cameras rendered per step (drawn at random from the 5)
  val_frames: 1
  eval_frames: null
  lpips_trunk: null              # AlexNet trunk for the evaluation's LPIPS (absent: reported as unavailable)
  num_workers: 0
  seed: 0
optim:
  lr: 2.0e-3                     # ours: lower than experiment=agam (one frame of 5 views overfits)
  weight_decay: 0.0
  betas: [0.9, 0.99]
  warmup_steps: 10
  total_steps: null
  min_lr_ratio: 0.1
trainer:
  max_steps: 150                 # ours: ~3.5 s a step (28869 Gaussians, 2 views of 160x142, 2x supersampled) on one core of this CPU
  val_check_interval: 150
  num_sanity_val_steps: 0
  log_every_n_steps: 10
checkpoint:
  every_n_steps: 150
eval_baselines: []
