# CPU-sized Triplane-Gaussian analogue (docs/triplane_gs.md): the tiny MoReMouse encoder and triplane
# decoder (model/tiny.yaml, random init), a point decoder and a Gaussian head, splatted by the
# project's Gaussian renderer. Sizes are ours (CPU); model/triplane_gs.yaml has Triplane-Gaussian's.
encoder:
  name: vit_tiny
  image_size: 64
  patch_size: 8
  dim: 128
  depth: 2
  heads: 4
decoder:
  name: transformer
  plane_size: 16
  channels: 64
  num_layers: 2
  num_heads: 4
  head_dim: 16
  out_channels: 16
  upsample: 4            # -> triplanes 3 x 16 x 64 x 64 (as model/tiny.yaml)
  gradient_checkpointing: false
field:                   # the Gaussian head: triplane features (+ pixel features) at each point -> Gaussians
  name: gaussian_mlp
  radius: 0.87
  aggregate: concat
  width: 32              # ours (TGS: 128)
  hidden_layers: 2       # TGS: 2 hidden layers, SiLU
  activation: silu
  embedding_channels: 3
  max_offset: 0.0544     # TGS rule (restrict_offset): ±half a triplane token cell, here 0.87/16 (16² tokens)
  max_scale: 0.1         # ours: scale clip in scene units (TGS 0.2 in its radius-0.6 frame; the tiny model
                         # has ~2000 Gaussians, so fewer, larger splats than TGS's 16384 would otherwise need)
  init_log_scale: -4.0   # ours: first scale e^-4 ≈ 0.018 units ≈ 2 px at 128² (TGS: e^-5 in its frame)
  init_opacity: 0.1      # TGS
renderer:
  name: triplane_gaussians
  radius: 0.87
  point_decoder:
    num_points: 256      # ours (TGS: 2048 point tokens)
    width: 64            # ours (TGS: 512)
    num_layers: 2        # ours (TGS: 10)
    num_heads: 4
    head_dim: 16
    upsample: [2, 4]     # TGS's upsampling factors -> 256 x 8 = 2048 Gaussians
    up_width: 32         # ours: hidden width of the upsampling MLPs
    up_step: 0.06        # ours: largest child offset of the first upsampling stage (halved at the next)
    init_radius: 0.4     # ours: the learned base point set starts uniform in this ball (scene units)
    seed: 0
  splatter:
    name: gaussians
    backend: auto        # the pure-torch tile rasteriser on the CPU, gsplat on CUDA when installed
    tile_size: 16
  background: white
  crop_pixels: true      # a pixel batch renders its bounding window of each view, then gathers (ours)
  normals: false
# training hints (as model/tiny.yaml): validate on whole 64² views; train on one 32x32 patch of pixels
# 2 apart per 128² target (the splatter renders the 63² window around it, then gathers the patch)
render_resolution: 64
rays_per_view: null
patch_size: 32
patch_stride: 2
# CPU deviations shared with model/tiny.yaml, so the two tiny models are compared like for like: the
# world frame with the pixel-aligned lift (the network is given the input camera's pose). The
# Gaussian head then gets the pixel features at each point's projection: our analogue of TGS's
# projected image features. TGS itself works in the input-view frame (relative_pose: true).
frame: world
input_camera: none
lift: pixel_aligned
