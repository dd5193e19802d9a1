# Triplane-Gaussian analogue at Triplane-Gaussian's published sizes (its config.yaml, github.com/
# VAST-AI-Research/TriplaneGaussian) where this framework has the component; the rest is marked ours.
# docs/triplane_gs.md. Random-init build (no weights needed): model.encoder.pretrained=null
encoder:
  name: dinov2
  pretrained: facebook/dinov2-base   # TGS: facebook/dinov2-base (hub id in the HF cache or a local folder)
  image_size: 252                     # TGS cond_width/height 252 -> 18 x 18 patch tokens + CLS, 768 channels
  freeze: false                       # TGS fine-tunes the backbone of its triplane branch
  local_files_only: true
decoder:
  name: transformer
  plane_size: 32         # TGS triplane tokens 3 x 32 x 32
  channels: 512          # TGS
  num_layers: 10         # TGS
  num_heads: 8           # TGS
  head_dim: 64           # TGS
  cross_attention_dim: 768
  out_channels: 80       # TGS post-processor: ConvTranspose2d k=2, s=2 -> 3 x 80 x 64 x 64
  upsample: 2
  gradient_checkpointing: true
field:
  name: gaussian_mlp
  radius: 0.87           # ours: the framework's scene cube (TGS: 0.6 in its own normalisation)
  aggregate: concat      # TGS feature_reduction: concat
  width: 128             # TGS GS MLP: 128 neurons
  hidden_layers: 2       # TGS: 2 hidden layers
  activation: silu       # TGS
  embedding_channels: 3  # ours (MoReMouse's geodesic embedding as extra colour channels)
  max_offset: 0.0272     # TGS restrict_offset: ±half a 32² token cell (0.6/32 there), here 0.87/32
  max_scale: 0.29        # TGS clip_scaling 0.2 in its radius-0.6 frame, scaled to the 0.87 cube
  init_log_scale: -5.0   # TGS init_scaling
  init_opacity: 0.1      # TGS init_density
renderer:
  name: triplane_gaussians
  radius: 0.87
  point_decoder:
    num_points: 2048     # TGS num_pcl: 2048 learnable point tokens
    width: 512           # TGS
    num_layers: 10       # TGS point-cloud transformer: 10 layers, 8 heads x 64
    num_heads: 8
    head_dim: 64
    upsample: [2, 4]     # TGS up_factors -> 16384 Gaussians (TGS: Snowflake SPD blocks; ours: PointSplit)
    up_width: 128        # ours (TGS SPD dim_feat: 128)
    up_step: 0.06        # ours
    init_radius: 0.4     # ours
    seed: 0
  splatter:
    name: gaussians
    backend: auto        # gsplat on CUDA when installed, else the pure-torch rasteriser
    tile_size: 16
  background: white      # TGS background_color [1, 1, 1]
  crop_pixels: true
  normals: false
# training hints (ours: TGS renders whole views; the paper gives no Triplane-GS training resolution):
# whole target views at 256² (a splatter renders whole images at no extra cost per Gaussian)
render_resolution: 256
rays_per_view: null
patch_size: null
patch_stride: 1
# TGS reconstructs relative to its input camera (relative_pose: true) = the input_view frame, and
# conditions its DINOv2 tokens on the input camera (c2w + intrinsics modulation; with the relative
# pose only the intrinsics vary) = our intrinsics token (a token, not modulation: ours). Its GS MLP
# and its triplane tokens get image features projected onto the points: our pixel_aligned lift is
# the analogue (pixel features + position at every point; back-projected patch features on the
# triplane queries), not the same features (TGS: DINOv2 + RGB + mask, 773 channels).
frame: input_view
input_camera: intrinsics
lift: pixel_aligned
