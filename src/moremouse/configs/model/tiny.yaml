# CPU-sized MoReMouse: the paper pipeline with small widths (random init throughout) plus one
# CPU deviation, the pixel-aligned image lift (`lift` below).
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
  upsample: 4          # -> triplanes 3 x 16 x 64 x 64 (32² gave ~2 texels across the body: blobs)
  gradient_checkpointing: false
  base_planes: true    # ours, not in the paper: a learned input-independent triplane added to the output
                       # (the randomly initialised transformer alone is slow to shape the planes; docs/results.md)
field:
  name: multihead_mlp
  radius: 0.87
  aggregate: concat
  width: 32
  trunk_layers: 4
  head_layers: 1
  embedding_channels: 3
  heads: [density, features, deformation]
  color_channels: 8    # ours, not in the paper: the last 8 triplane channels feed a colour trunk of their own
                       # under the features head (RGB + embedding), the other 8 the geometry heads' trunk
renderer:
  name: nerf
  radius: 0.87
  num_samples: 32
  density_bias: -1.0
  density_activation: trunc_exp
  background: white
  chunk_size: 8192
  normals: false
  checkpoint: false
  occupancy: true      # not in the paper, speed only: renders without grad skip the empty cells of a
                       # per-render density grid and stop rays at transmittance 1e-4 (agreement with the dense
                       # render: docs/benchmarks.md); false = the dense renderer
# training hints for the system: validate on whole target views at 64^2; train on one 32x32 patch
# of pixels 2 apart per 128^2 target view (1024 rays spanning 63 px, about the mouse), so image-space
# terms (SSIM, LPIPS) apply. rays_per_view: N (with patch_size: null) draws N scattered pixels instead.
render_resolution: 64
rays_per_view: null
patch_size: 32
patch_stride: 2
# reconstruction frame (ours: the paper does not say): world = the dense-view scene frame; input_view
# = the scene rotated so the input camera has rotation I (LRM style; the paper's real-data protocol,
# fixed cameras with the mouse "centered and aligned across input-output views", suggests this one)
frame: world
# input-camera conditioning: none (paper) or intrinsics (one extra context token from the
# preprocessed input camera's K, i.e. the preprocessing zoom)
input_camera: none
# image lift (moremouse.models.lifting): none = the paper's learned triplane queries only; the
# rest are our own additions, not in the paper: project = queries also get the patch features back-projected through the input camera;
# project_skip / project_pixels = also added to the output planes (from patches / a pixel conv map);
# pixel_aligned = project + every field query gets the pixel features at its projection and its
# position. CPU deviation: pixel_aligned (with frame world the network is given the input camera's
# pose in the scene frame, which the paper's network infers from the image). Measurements: docs/results.md
lift: pixel_aligned
