# moremouse-export-eval: the evaluation inputs and cameras for methods run elsewhere (docs/methods.md).
# The same scenes, input views and preprocessing as moremouse-eval with the same data and eval settings.
defaults:
  - _self_
  - paths: default
  - hydra: default
  - body: procedural
  - pose_prior: default
  - data: tiny
  - eval: default            # read: seed, input_fraction, input_size, resolution, max_scenes

task_name: export_eval
data_root: null     # an existing dense-view dataset folder; null = the `data` config (generated if absent)
out: null           # export folder; null = the Hydra run dir
overwrite: false    # true: write into a non-empty `out`; false refuses it
