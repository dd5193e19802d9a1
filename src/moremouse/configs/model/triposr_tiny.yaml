# CPU-size twin of model/triposr.yaml: the same components and structure (DINO-style ViT with
# interpolated position embeddings, TripoSR triplane transformer with GroupNorm / GEGLU blocks,
# x2 transposed-conv upsampler, 9-layer SiLU NeRF MLP, TripoSR's renderer conventions) with tiny
# widths, random init. Widths, sample count and the speed options are ours.
encoder:
  name: dino_vit
  pretrained: null
  image_size: 64            # 8 x 8 patches of 8 px + CLS
  config: {hidden_size: 64, num_hidden_layers: 2, num_attention_heads: 4, intermediate_size: 128,
           patch_size: 8, image_size: 32}   # 4 x 4 position embeddings, interpolated like TripoSR's 14 x 14
decoder:
  name: triposr
  plane_size: 16
  channels: 64
  num_layers: 2
  num_heads: 4
  head_dim: 16
  norm_groups: 32
  out_channels: 16
  upsample: 2               # -> triplanes 3 x 16 x 32 x 32
  gradient_checkpointing: false
field:
  name: multihead_mlp
  radius: 0.87
  aggregate: concat
  width: 32
  trunk_layers: 9
  head_layers: 0
  activation: silu
  embedding_channels: 0
  heads: [density, features]
renderer:
  name: triposr_nerf
  radius: 0.87
  num_samples: 32
  density_bias: -1.0
  density_activation: trunc_exp   # ours: exp's values with a clamped gradient (training from scratch)
  background: white
  bounds: box
  step: normalized
  axes: triposr
  chunk_size: 8192
  normals: false
  checkpoint: false
  occupancy: true           # ours, speed only (renders without grad; see model/tiny.yaml)
pretrained_triposr: null    # a tiny twin has no official weights
render_resolution: 64
rays_per_view: null
patch_size: 32
patch_stride: 2
frame: input_view
input_camera: none
lift: none
