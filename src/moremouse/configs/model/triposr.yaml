# TripoSR (Tochilkin et al. 2024) as a configuration of the project's components: TripoSR's published
# architecture, not MoReMouse's. Values are TripoSR's (config.yaml of the Hugging Face model repo
# stabilityai/TripoSR, facebook/dino-vitb16's config.json, TripoSR's code; sources: docs/triposr.md)
# unless marked "ours". Official weights: `huggingface-cli download stabilityai/TripoSR --local-dir DIR`,
# then model.pretrained_triposr=DIR (strict key mapping: moremouse.models.triposr_weights).
encoder:
  name: dino_vit            # HF ViTModel in facebook/dino-vitb16's architecture (768 wide, 12 layers, patch 16)
  pretrained: null          # null = that architecture with random init; TripoSR's checkpoint holds its weights
  image_size: 512           # TripoSR cond_image_size: 32 x 32 patch tokens + CLS
  freeze: false
  local_files_only: true
  gradient_checkpointing: true   # ours, memory only (same outputs)
  pos_interpolation: legacy # 14x14 position table -> 32x32 as transformers 4.35 (TripoSR's pin) resamples it
decoder:
  name: triposr             # triplane tokenizer + Transformer1D + TriplaneUpsampleNetwork
  plane_size: 32            # learnable tokens 3 x 32 x 32
  channels: 1024            # token width
  num_layers: 16
  num_heads: 16
  head_dim: 64
  cross_attention_dim: 768  # the ViT's width
  norm_groups: 32           # Transformer1D's GroupNorm
  out_channels: 40          # ConvTranspose2d 1024 -> 40, kernel = stride = 2
  upsample: 2               # -> triplanes 3 x 40 x 64 x 64
  gradient_checkpointing: true   # ours, memory only
field:
  name: multihead_mlp       # TripoSR's NeRFMLP: 9 hidden SiLU layers of 64, then density 1 + colour 3
  radius: 0.87
  aggregate: concat         # feature_reduction concat: 3 x 40 = 120 inputs
  width: 64
  trunk_layers: 9
  head_layers: 0            # the output layer is split into the density and colour heads (one Linear each)
  activation: silu
  embedding_channels: 0     # TripoSR decodes RGB only
  heads: [density, features]
renderer:
  name: triposr_nerf        # the nerf renderer with TripoSR's bounds, step and axes (triposr_renderer.py)
  radius: 0.87
  num_samples: 128
  density_bias: -1.0
  density_activation: exp
  background: white         # TripoSR composites over white
  bounds: box               # samples inside the cube [-0.87, 0.87]^3 (shrunk by 1e-3)
  step: normalized          # delta = 1 / num_samples
  axes: triposr             # triplanes in TripoSR's frame (input camera on +x, z up)
  chunk_size: 4096          # ours, memory only
  normals: false
  checkpoint: true          # ours, memory only
  occupancy: false          # TripoSR's dense renderer (true: our empty-space skipping, speed option)
pretrained_triposr: null    # folder with TripoSR's model.ckpt / model.safetensors; null = random init
# training hints (ours; the MoReMouse paper config's: TripoSR's own training crops are not used here)
render_resolution: 128
rays_per_view: null
patch_size: 64
patch_stride: 6
frame: input_view           # TripoSR (LRM): the triplanes are aligned with the input camera
input_camera: none          # TripoSR reads the image only
lift: none
