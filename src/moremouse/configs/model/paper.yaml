# MoReMouse as in the paper appendix (Table "MoReMouse Architecture and Training Hyperparameters").
# Random-init build (no weights needed): model.encoder.pretrained=null
encoder:
  name: dinov2
  pretrained: facebook/dinov2-base   # hub id (must be in the HF cache) or a local snapshot folder
  image_size: 378                     # -> 27 x 27 patch tokens + CLS, 768 channels
  freeze: false
  local_files_only: true
decoder:
  name: transformer
  plane_size: 64
  channels: 512
  num_layers: 12
  num_heads: 16
  head_dim: 64
  cross_attention_dim: 768
  out_channels: 80
  upsample: 2          # -> triplanes 3 x 80 x 128 x 128
  gradient_checkpointing: true
field:
  name: multihead_mlp
  radius: 0.87
  aggregate: concat
  width: 64
  trunk_layers: 10
  head_layers: 1
  embedding_channels: 3
  heads: [density, features, deformation]
renderer:
  name: nerf
  radius: 0.87
  num_samples: 128
  density_bias: -1.0
  density_activation: trunc_exp
  background: white
  chunk_size: 4096
  normals: false
  checkpoint: true
  occupancy: true      # not in the paper, speed only: renders without grad skip the empty cells of a
                       # per-render density grid and stop rays at transmittance 1e-4 (agreement with the dense
                       # render: docs/benchmarks.md); false = the dense renderer
# training hints: validation renders whole target views at 128²; each training step renders one
# random 64² patch of every 800² target on a stride-6 grid (4096 rays spanning 379 px, about the
# mouse: a 128²-like crop) so the LPIPS term sees images. The paper does not say how rays are drawn.
render_resolution: 128
rays_per_view: null
patch_size: 64
patch_stride: 6
# reconstruction frame (ours: the paper does not say which frame its triplanes live in): world = the
# dense-view scene frame (the network infers the input viewpoint from the image); input_view = the
# scene rotated so the input camera has rotation I (LRM style; the preprocessing's scale normalisation
# makes it scale-ambiguous). The paper's real-data protocol (fixed calibrated cameras, the mouse
# "centered and aligned across input-output views") implies cameras relative to the input view.
frame: world
# input-camera conditioning: none (paper) or intrinsics (one extra context token from the
# preprocessed input camera's K, i.e. the preprocessing zoom)
input_camera: none
# image lift: none = the paper's learned triplane queries only; the other values
# (project, project_skip, project_pixels, pixel_aligned; moremouse.models.lifting) are our own
# additions, not in the paper
lift: none
