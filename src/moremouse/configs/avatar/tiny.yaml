# CPU-sized AGAM avatar (the embedded default; options of moremouse.avatar.model.AGAMAvatar).
# The paper gives neither U nor the StyleUNet sizes: every size here is ours.
uv_resolution: 128          # U: attribute maps are U x U, one Gaussian per valid texel (+ one per face no texel covers)
networks:                   # StyleUNets and the maps each predicts (every map once)
  geometry: [offset, opacity, rotation, scale]
  appearance: [color]
base_channels: 16           # StyleUNet channels at full resolution (doubled per level)
depth: 3                    # stride-2 levels (U must be divisible by 2**depth)
style_dim: 32               # style vector size of the modulated convolutions
max_channels: 128
pose_code: false            # false: style from a learned constant (the network sees the pose only through the position map)
embedding: true             # render the geodesic-embedding colours as extra channels
texel_bias: true            # ours: learnable per-texel bias maps added to the StyleUNet outputs (faster convergence on CPU)
bias_gain: 4.0               # ours: with Adam, 4x the learning rate on the bias maps
offset_scale_mm: 1.0        # ours: Δμ (mm) = raw map value x this
init_opacity: 0.9           # ours: initial Gaussian opacity
init_scale: 0.5             # ours: initial in-plane Gaussian size in texels (mm a texel spans on its face)
init_thickness: 0.2         # ours: initial size along the rest face normal, relative to the in-plane size
init_color: 0.5             # ours: initial grey, used unless init_texture
init_texture: false         # start the colours from the body's UV texture (the synthetic capture's own texture: off here)
background: [0.86, 0.86, 0.87]   # RGB behind the avatar; the synthetic capture's background
init_size: texel             # ours: what init_scale multiplies: texel (mm a texel spans) or knn (mean distance to 3 nearest Gaussians)
supersample: 1              # ours: render at s x the camera resolution and average s x s blocks (box-filter antialias)
splatter:                   # registry kind splatter (torch on CPU, gsplat on CUDA when installed)
  name: gaussians
  backend: auto
  eps2d: 0.01                 # ours (as the mesh splat renderer): the splatter default 0.3 px² grows silhouettes by ~1 px
  antialiased: false          # ours: gsplat's "antialiased" mode (opacity x sqrt(det Σ2d / det(Σ2d + eps2d·I)))
loss:                       # moremouse.avatar.loss.AvatarLoss weights
  l1: 1.0                   # paper
  ssim: 0.2                 # paper λ_SSIM
  lpips: 0.1                # paper λ_LPIPS; used only with the real ImageNet AlexNet trunk, else recorded as absent
  tv: 0.01                  # TV on the predicted maps: the paper uses TV without a weight (ours)
  offset: 0.0               # ours: mean squared offset Δμ (mm²); off
  mask: 0.0                 # ours: L1 between rendered opacity and the capture mask; off
  lpips_trunk: null         # AlexNet trunk file (null: torch hub cache or $MOREMOUSE_LPIPS_TRUNK)
