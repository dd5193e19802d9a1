# moremouse-eval: methods on the held-out dense-view evaluation set.
defaults:
  - _self_
  - paths: default
  - hydra: default
  - body: procedural
  - pose_prior: default
  - data: tiny
  - eval: default            # configs/eval/: one group shared with moremouse-train

task_name: eval
ckpt_path: null     # shorthand for methods.moremouse={name: moremouse, ckpt_path: ...}
ckpt: null          # deprecated alias of ckpt_path
methods:            # label -> {name: <baseline registry key>, ...constructor args}
  template:         # rest-pose body model: ignores the image
    name: template
  mean_target:      # per camera, the mean ground truth of training frames: the best constant prediction
    name: mean_target
    num_frames: 64  # training frames averaged (evenly spread); null = all
data_root: null     # an existing dense-view dataset folder; null = the `data` config (generated if absent)
out: null           # null = the Hydra run dir
overwrite: false    # true: write into a non-empty `out` (replacing its results); false refuses it
