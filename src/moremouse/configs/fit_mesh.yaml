# moremouse-fit-mesh: fit the body model's pose parameters Ψ = {θ, B, r, t, s} to a mesh with the
# body's own topology (vertex order), e.g. the MAMMAL 6-view fits of markerless_mouse_1. Example:
#   moremouse-fit-mesh mesh=.../mammal_fits_world_mm/mouse_frame0.obj out=/tmp/frame0_psi.npz
# The fit and all its settings are ours (the paper takes Ψ from MAMMAL's own fitter); docs/fit_mesh.md.
defaults:
  - paths: default
  - hydra: default
  - body: mammal
  - _self_

task_name: fit_mesh
mesh: ???          # target mesh: OBJ (vertex order kept), PLY/OFF (trimesh, process=False) or a mouse_txt folder;
                   # or a list [a.obj, b.obj, ...] of frames, fitted in order into a batch of T
out: ???           # output .npz with the PoseParams fields (theta, bone_lengths, rotation, translation, scale)
report: null       # JSON report path; null = out with the suffix .json
overwrite: false   # true: replace an existing out / report; false refuses them before the fit
mm_per_unit: 1.0   # millimetres per mesh unit: 1 for DANNCE world mm, 180 for dense-view scene units
fit:               # moremouse.body.fit_mesh.MeshFitOptions
  iterations: [30, 60, 1000]   # L-BFGS iterations: global (r, t, s), trunk joints, everything
  pose_weight: 1.0e-2          # weight of the mean squared canonical joint delta (rad²) against the
                               # mean squared vertex error (mm²)
  limit_weight: 1.0            # weight of the mean squared violation of the pose prior's joint limits (rad²)
  bone_weight: 1.0e-2          # weight of the mean squared bone-length parameter (0 = rest lengths)
  fit_bones: true              # fit the bone-length parameters B (false: keep them at 0)
  subsample: 2000              # vertices used by the first two stages (every k-th vertex)
  history: 50                  # L-BFGS history size
warm_start: true   # list of meshes: start each frame from the previous frame's fit (no Procrustes)
warm_fit: null     # options for the warm-started frames, e.g. {iterations: [0, 0, 400]}; null = `fit`
