# moremouse-render: generate the dense-view train + eval sets (resumable) and a preview grid.
# `data=paper` gives the paper's scale; see docs/dataset_format.md for multirun / multi-GPU.
defaults:
  - paths: default
  - hydra: default
  - body: procedural
  - pose_prior: default
  - data: tiny
  - scene_source: null       # scene_source=agam: render the dense-view data from a trained avatar
  - _self_

task_name: render
preview_scenes: 4       # scenes in <run dir>/preview.png (RGB | embedding | mask | depth); 0 = none
progress: true
