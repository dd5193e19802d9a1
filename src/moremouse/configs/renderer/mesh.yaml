# Pure-PyTorch differentiable triangle rasterizer (moremouse.render.mesh.MeshRenderer)
name: mesh
tile_size: 8            # binning tile edge (px)
soft_sigma: 0.5         # soft-silhouette falloff (px)
soft_silhouette: true   # soft alpha + antialiased colour at silhouette edges
background: [0.0, 0.0, 0.0]
faces_per_chunk: 8192   # (face, tile) pairs per rasterization chunk (memory bound)
distort: true           # apply the cameras' lens distortion per vertex
pixel_center: 0.5       # pixel (i,j) sampled at (j+0.5, i+0.5), as Cameras.pixel_rays
