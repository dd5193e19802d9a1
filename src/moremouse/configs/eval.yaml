# moremouse-eval: methods on the held-out dense-view evaluation set.
defaults:
  - _self_
  - paths: default
  - hydra: default
  - body: procedural
  - pose_prior: default
  - data: tiny

task_name: eval
ckpt: null          # shorthand for methods.moremouse={name: moremouse, ckpt_path: ...}
methods:            # label -> {name: <baseline registry key>, ...constructor args}
  template:
    name: template
data_root: null     # an existing dense-view dataset folder; null = the `data` config (generated if absent)
out: null           # null = the Hydra run dir
eval:
  max_scenes: null
  hull_resolution: 64
  hull_step: 0.5
  input_fraction: ${data.sample.input_fraction}
  seed: 0
  lpips_trunk: null
  allow_random_lpips_trunk: false
  preview_scenes: 4
  resolution: null         # square side methods render and are scored at; null = the stored views' size
