# @package _global_
# AGAM, the animatable Gaussian mouse avatar (issue #13), trained on a multi-view capture.
# Embedded default: a synthetic 6-camera capture of the procedural mouse (DANNCE-like rig) rendered
# on first use into ${paths.data_dir}/capture-<hash>; camera 5 and the last 20 % of the frames are
# held out and scored. The capture is rendered from the textured mesh, so that mesh is the ground
# truth here. Sizes and schedule are ours (CPU minutes). Paper scale: experiment=agam_paper.
defaults:
  - /avatar: tiny
  - override /stage2: none       # one training stage (no DMTet)
experiment_name: agam
avatar:
  supersample: 2                 # ours: box-filter antialias (splats are sub-pixel; edges dominate the error)
  init_scale: 0.75               # ours: wider surfels (fewer holes at grazing angles)
  init_thickness: 0.5            # ours: thicker surfels (rims seen edge-on stay covered)
system: agam
body:
  name: procedural
  target_vertices: 2000          # ours: a coarser procedural mouse so that 128² texels cover most faces
avatar_data:
  root: null                     # a capture folder (docs/capture_format.md); null = the synthetic capture below
  synthetic:                     # moremouse-capture settings (configs/capture.yaml) of the generated capture
    num_frames: 80
    fps: 10                      # ours: 8 s of the synthetic behaviours (100 fps would give 0.8 s of little motion)
    seed: 0
    image_size: 384              # longer image side (px) of the DANNCE-like 1152x1024 rig (1/3 of it; ours)
    calibration: null            # null = built-in dannce_like rig
    calibration_size: null
    keep_distortion: true
    arena_center: auto
    background: ${avatar.background}
    frames_per_call: 4
    save_vertices: false
    progress: false
    renderer:
      name: mesh
      soft_silhouette: true      # antialiased edges (as capture=paper); hard aliased edges cannot be matched by smooth splats
    preview:
      num_frames: 2
      tile_width: 96
  frame_range: null              # [start, stop) frame numbers to use (null: all)
  num_frames: null               # frames uniformly spaced in that range (null: all)
  holdout_frames: 0.2            # the last 20 % of the used frames are scored, never trained on (unseen poses)
  holdout_cameras: [5]           # camera names or indices scored, never trained on
  views_per_step: 1              # ours: training cameras rendered per step (drawn at random)
  val_frames: 2                  # held-out (and as many training) frames scored at each validation
  eval_frames: 16                # frames of each kind in the final evaluation (16 = every held-out frame; 16 of the 64 training frames in camera 5)
  lpips_trunk: null              # AlexNet trunk for the evaluation's LPIPS (absent: reported as unavailable)
  num_workers: 0
  seed: 0
optim:
  lr: 5.0e-3                     # ours
  weight_decay: 0.0
  betas: [0.9, 0.99]
  warmup_steps: 20
  total_steps: null
  min_lr_ratio: 0.1
trainer:
  max_steps: 350                 # ours: ~1.2 s a step on one core of this CPU
  val_check_interval: 175
  log_every_n_steps: 10
checkpoint:
  every_n_steps: 175
