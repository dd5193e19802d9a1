# @package _global_
# Seconds-long end-to-end run for tests: a handful of 32-px scenes, 3 steps, tiny evaluation.
experiment_name: smoke
data:
  generation:
    num_frames: 12
    resolution: 32
    train:
      max_frames: 2
      sets_per_frame: 1
      views_per_scene: 4
    eval:
      max_frames: 2
    scenes_per_shard: 2
  sample:
    input_size: null
  loader:
    batch_size: 2
    val_scenes: 1
loss:
  terms:
    lpips:
      weight: 0.0
model:
  render_resolution: 16
  patch_size: 12     # 12 px at stride 2 span 23 of the 32-px views
  renderer:
    num_samples: 8
trainer:
  max_steps: 3
  val_check_interval: 2
  log_every_n_steps: 1
  enable_progress_bar: false
checkpoint:
  every_n_steps: 2
optim:
  warmup_steps: 1
eval:
  hull_resolution: 24
  preview_scenes: 1
stage2:                # a few steps of the explicit-mesh stage on a coarse grid
  model:
    renderer:
      grid_resolution: 16
      export_resolution: 16
    render_resolution: 16
  trainer:
    max_steps: 2
    val_check_interval: 2
  checkpoint:
    every_n_steps: 2
