# Embedded default dense-view dataset: small enough to generate in a few minutes on 2 CPU cores.
# Everything under `generation` (plus the body and pose_prior configs) changes the pixels and is
# hashed into the folder name: ${paths.data_dir}/dense_view-<hash>.
name: dense_view_datamodule
root: null              # null = ${paths.data_dir}/dense_view-<hash>; set to use a fixed folder
generation:
  source:
    name: mesh_body     # scene_source key
    background: white   # white | black | grey level | [r, g, b]
    center: centroid    # ours: centroid (vertex mean) | origin (body-model origin, the paper's placement).
                        # The procedural mesh reaches +0.70 units along +y (tail) from its origin, past
                        # the 0.59-unit half-width of the frame at the origin: the centroid keeps it in view.
    # color_mapping: remapped  # default (ours); `paper` = H = PCA1, S = PCA2 over [0, 1], V = 1
  renderer:                 # renderer key (moremouse-list renderer): mesh | gaussians (the mesh splatted
    name: mesh              # as one flat Gaussian per face); options = its constructor's arguments
    soft_silhouette: false  # the soft AA pass is ~half the CPU render time; paper.yaml turns it on
  num_frames: 3000      # 30 s at 100 fps: first third -> train, last third -> eval (evenly subsampled
                        # below), so train and eval poses come from different stretches of behaviour
  seed: 0               # view-set seeds derive from (seed, frame, set)
  resolution: 128       # 200 train scenes x 8 views + 48 eval scenes x 4 views at 128 px. 64 px renders make the
                        # zoomed-in input crop a blur (a front view is ~8 px wide) and cost ~1 dB
  radius: 2.22
  fov_deg: 29.86
  train:
    max_frames: 100     # null = every frame of the first third
    sets_per_frame: 2
    views_per_scene: 8
    include_poles: true # top-down and bottom-up views
    jitter: 0.0
    # rig: {name: ring, elevation_deg: 20}  # another `rig` component (moremouse-list rig) instead of the
    #                     # sphere; it gets radius, fov_deg, resolution, num_views (= views_per_scene), seed,
    #                     # include_poles and jitter where its signature takes them, its own options override
  eval:
    max_frames: 48      # 144 held-out views. With 16 frames the 95% interval of the model-minus-template
                        # difference over frames was too wide to call either way (PSNR [-0.01, +1.96] dB)
    views: [front, back, left, right]
    # rig: {name: ...}    # another `rig` component instead of eval4 (gets radius, fov_deg, resolution)
  scenes_per_shard: 25
# Generation engine: single (default), or lightning (Trainer.predict, one shard per batch, DDP ranks).
engine:
  name: single
  devices: 1
  accelerator: auto
  num_nodes: 1
shard_range: null       # [start, stop) of the global shard list (train shards, then eval) for multirun
sample:
  num_target_views: 1   # paper: one input + one target view per scene
  input_fraction: 0.75  # mask bounding extent / image side after input preprocessing
  input_size: [64, 64]  # [H, W] of the preprocessed input; null = rendered size (the tiny encoder reads 64²)
  seed: 0               # view choice of the (deterministic) val / test samples
loader:
  batch_size: 4
  num_workers: 0
  val_scenes: 4
