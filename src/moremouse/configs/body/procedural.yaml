# Built-in procedural C57BL/6 mouse (no external files); mm, head -y, z up.
name: procedural
resolution: 1.3        # marching-cubes voxel (mm): 1.3 -> 7283 vertices (1.0 -> ~12k; the paper's MAMMAL mesh has 13059)
target_vertices: null  # set to override resolution
blend_mm: 2.0
smooth_iters: 12
texture_size: 512
seed: 0
use_cache: true
