# moremouse-capture: render a markerless_mouse_1-like multi-view sequence into the capture layout
# (docs/capture_format.md). Defaults fit a small CPU; `capture=paper` gives the paper's scale.
defaults:
  - paths: default
  - hydra: default
  - _self_
  - optional capture: null   # presets (capture=paper / capture=tiny) override the values below

task_name: capture
out: null                 # capture folder; null = <hydra run dir>/capture. Re-running on it resumes.
num_frames: 300
fps: 100
seed: 0
image_size: 256           # longer image side in px (cameras resized keeping aspect); null = as calibrated
calibration: null         # label3d_dannce.mat / cameras.json / calibration.toml; null = built-in dannce_like rig
calibration_size: null    # [W, H] of the raw video for DANNCE files (default 1152x1024)
keep_distortion: true     # render with the calibration's lens distortion (false: drop it); cameras.json matches
arena_center: auto        # auto = floor point the rig looks at; or [x, y, z] mm added to the trajectory
background: [0.86, 0.86, 0.87]   # open-field floor (white arena) colour behind the mouse
frames_per_call: 2        # frames batched per renderer call (x all cameras)
save_vertices: false      # also store posed vertices (V,3) in params/<frame>.npz
progress: true

body:
  name: procedural
pose_prior:
  name: synthetic
  seed: ${seed}
renderer:
  name: mesh
  soft_silhouette: false  # hard z-buffer masks: ~2x faster on CPU; paper preset turns antialiasing on

preview:
  num_frames: 4
  tile_width: 160
