# Paper-scale AGAM avatar: "a set of StyleUNets" (one per attribute map) on a 512 x 512 UV layout.
# The paper states neither U nor the network sizes: 512 (the size of the real MAMMAL UV texture in
# the assets) and the StyleAvatar-like widths below are ours.
uv_resolution: 512
networks:                   # one StyleUNet per map (the paper: "a set of StyleUNets")
  offset: [offset]
  color: [color]
  opacity: [opacity]
  rotation: [rotation]
  scale: [scale]
base_channels: 32
depth: 5                    # 512 -> 16
style_dim: 512
max_channels: 512
pose_code: false            # the paper conditions the StyleUNets on the position map only
embedding: true
texel_bias: false           # network outputs only, as the paper
bias_gain: 1.0               # unused without texel_bias
offset_scale_mm: 1.0
init_opacity: 0.9
init_scale: 0.5             # ours: initial in-plane Gaussian size in texels (mm a texel spans on its face)
init_thickness: 0.2         # ours: initial size along the rest face normal, relative to the in-plane size
init_color: 0.5
init_texture: false
background: [0.0, 0.0, 0.0] # real frames: background removed with the masks
init_size: texel             # ours: what init_scale multiplies: texel (mm a texel spans) or knn (mean distance to 3 nearest Gaussians)
supersample: 1              # ours: render at s x the camera resolution and average s x s blocks (box-filter antialias)
splatter:
  name: gaussians
  backend: auto
  eps2d: 0.01                 # ours: small low-pass dilation (silhouettes stay tight)
  antialiased: false          # ours: gsplat's "antialiased" mode (opacity x sqrt(det Σ2d / det(Σ2d + eps2d·I)))
loss:
  l1: 1.0                   # paper
  ssim: 0.2                 # paper
  lpips: 0.1                # paper (real AlexNet trunk only)
  tv: 0.01                  # ours (paper: TV, weight not given)
  offset: 0.0
  mask: 0.0
  lpips_trunk: null
