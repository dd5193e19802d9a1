# Stage 2 of the embedded default: the explicit-mesh (DMTet) stage fine-tuned from the NeRF stage's
# weights (paper: 60 NeRF epochs, then 100 DMTet epochs; here a few hundred CPU steps).
# Each block is merged over the stage-1 config of the same name.
enabled: true
model:
  renderer:
    name: dmtet
    radius: ${model.field.radius}
    grid_resolution: 48        # tet-grid cells per axis in training (ours; paper isosurface 256³)
    export_resolution: 96      # default cells per axis of exported meshes
    grid_bound: 0.6            # half-size of the grid cube: the stage-1 density > level stays within |y| < 0.46
    sdf_source: density        # s = stage-1 density head + sdf_bias: stage 2 starts at the stage-1 level set
    sdf_bias: -3.0             # ours (paper -4.0): stage 2 starts at the stage-1 raw density 3 (σ = e² ≈ 7.4)
                               # level set (why: docs/results.md, two stages)
    deformation_fraction: 0.45 # largest vertex offset, fraction of a cell
    background: ${model.renderer.background}
    soft_sigma: 0.5            # soft-silhouette width (pixels): how silhouette gradients reach the surface
    soft_silhouette: true
  render_resolution: 64        # whole 64² target views (the mesh is rasterized whole anyway)
  patch_size: null
  rays_per_view: null
loss:
  terms:                       # added to the stage-1 terms; none of these is in the paper's objective
    sdf_sign: {name: regulariser, key: reg_sdf_sign, weight: 0.01}        # DMTet's SDF sign term
    deformation: {name: regulariser, key: reg_deformation, weight: 0.01}  # keep vertex offsets small
    normal_consistency: {name: regulariser, key: reg_normal, weight: 0.05}
    empty_shape: {name: regulariser, key: reg_empty, weight: 1.0}         # a scene without surface gets one back
optim:
  lr: 1.0e-3
  warmup_steps: 20
  total_steps: null            # = stage-2 trainer.max_steps
trainer:
  max_steps: 300
  val_check_interval: 100
checkpoint:
  every_n_steps: 100
