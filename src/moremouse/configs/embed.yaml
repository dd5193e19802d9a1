# moremouse-embed: geodesic surface embedding of a body model's rest mesh + its HSV vertex colours
# (paper: "Feature Embedding for Surface Consistency"). Example:
#   moremouse-embed out=emb.npz body=mammal preview=emb.png
#   moremouse-embed out=emb.npz mesh=/path/to/mesh.obj      # any triangle mesh instead of a body
defaults:
  - paths: default
  - body: procedural
  - hydra: default
  - _self_

task_name: embed
out: ???            # output .npz: embedding, colors, vertices, faces, stress, correlation, ...
mesh: null          # optional mesh file (obj/ply/off/...) or MAMMAL mouse_txt folder; replaces the body
mesh_scale: 1.0     # factor on the mesh file's coordinates (100 turns MAMMAL decimetres into mm)
preview: null       # optional PNG path: front / side / top views of the coloured mesh
preview_size: 384
preview_renderer: pil  # pil (fast painter's algorithm) | mesh (registered mesh renderer, slow on CPU)
cache: true         # reuse / store the embedding under ${paths.cache_dir}/embeddings
geodesic:
  method: heat      # heat (potpourri3d heat method) | dijkstra (edge-graph shortest paths)
  t_coef: 1.0       # heat time step factor, t = t_coef * mean_edge^2
loss:               # an embedding_loss registry key + its options
  name: stress      # stress (full matrix, SMACOF) | sampled_stress (random pairs, Adam)
  iterations: 20
  tol: 1.0e-4
dim: 3
block: 1024         # rows per block when streaming the V x V matrix
colors:
  hue_range: [0.0, 0.8]          # PCA_1 -> hue; [0, 1] is the literal paper mapping (wraps red to red)
  saturation_range: [0.25, 1.0]  # PCA_2 -> saturation; value is fixed at 1
  percentile: 0.0                # 0 = min-max normalisation; p > 0 = p..100-p quantiles, clipped
