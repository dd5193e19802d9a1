# Paper scale (MoReMouse "Dense-view Dataset" + appendix): 18000-frame sequence, the first 6000
# frames x 2 view sets x 64 views at 800x800 (12000 scenes); eval = the last 6000 frames x 4 views.
# Multi-GPU: data.engine.name=lightning data.engine.accelerator=gpu data.engine.devices=8
defaults:
  - tiny
  - _self_
generation:
  source:
    center: origin      # paper: the body model's own origin at the world origin (MAMMAL, paper_full's body,
                        # reaches 0.50 units from it). With body=procedural use center=centroid: from its
                        # origin the tail reaches 0.70 units, past the 0.59-unit half-width of the frame
    color_mapping: remapped  # ours (hue in [0, 0.8], saturation in [0.25, 1]); `paper` = the paper's
                        # H = PCA1, S = PCA2 over [0, 1], V = 1 (moremouse.data.sources.COLOR_MAPPINGS)
  renderer:
    name: mesh
    soft_silhouette: true   # antialiased silhouettes (soft alpha mask; ours: the paper renders its avatar)
  num_frames: 18000
  resolution: 800
  train:
    max_frames: null
    sets_per_frame: 2
    views_per_scene: 64
  eval:
    max_frames: null
  scenes_per_shard: 16
sample:
  input_size: null      # the preprocessed input keeps the rendered 800² (DINOv2 resizes to 378²)
loader:                 # ours: the paper gives no batch size
  batch_size: 8
  num_workers: 8
  val_scenes: 16
