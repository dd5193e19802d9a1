# Stage 2 at paper scale: DMTet fine-tuned from the NeRF stage for 100 epochs (paper), SDF bias -4.0
# (paper). Each block is merged over the stage-1 config of the same name.
enabled: true
model:
  renderer:
    name: dmtet
    radius: ${model.field.radius}
    grid_resolution: 128       # ours: the training tet grid (12.6M tets); the paper's isosurface resolution
    export_resolution: 256     # 256³ (paper) is used for exported meshes
    grid_bound: 0.6            # ours (see stage2/tiny.yaml)
    sdf_source: density
    sdf_bias: -4.0             # paper
    deformation_fraction: 0.45
    background: ${model.renderer.background}
    soft_sigma: 0.5
    soft_silhouette: true
  render_resolution: 256       # ours: whole target views at 256² (the NeRF stage trains on ray subsets)
  patch_size: null
  rays_per_view: null
loss:
  terms:                       # not in the paper's objective (see stage2/tiny.yaml)
    sdf_sign: {name: regulariser, key: reg_sdf_sign, weight: 0.01}
    deformation: {name: regulariser, key: reg_deformation, weight: 0.01}
    normal_consistency: {name: regulariser, key: reg_normal, weight: 0.05}
    empty_shape: {name: regulariser, key: reg_empty, weight: 1.0}
optim: {}
trainer:
  max_epochs: 100              # paper
  max_steps: -1
checkpoint:
  every_n_steps: 2000
