# A mesh splatted as one flat Gaussian per face (moremouse.render.gaussians.MeshSplatRenderer): the
# mesh-renderer interface, so data.generation.renderer / capture renderer can use it. The raw
# splatting of Gaussians (means, quats, ...) is the `splatter` kind, key gaussians.
# backend: auto = gsplat on CUDA when installed, else the pure-torch tile rasteriser.
name: gaussians
backend: auto
tile_size: 16
alpha_max: 0.99
eps2d: 0.01             # px² low-pass (ours; the splatter's 0.3 grows silhouettes by ~1 px)
max_entries: 4194304
background: [0.0, 0.0, 0.0]
disk_scale: 0.4         # disk std / sqrt(face area) (ours: no holes, mask IoU 0.95 with `mesh` at 128 px)
thickness: 0.1          # disk thickness / radius (ours)
opacity: 0.95           # peak opacity per disk (ours)
