# Differentiable 3D Gaussian splatting (moremouse.render.gaussians).
# backend: auto = gsplat on CUDA when installed, else the pure-torch tile rasteriser.
name: gaussians
backend: auto
tile_size: 16
alpha_max: 0.99
eps2d: 0.3
max_entries: 4194304
background: null
