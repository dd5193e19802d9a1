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
  template:         # rest-pose body model: ignores the image
    name: template
  mean_target:      # per camera, the mean ground truth of training frames: the best constant prediction
    name: mean_target
    num_frames: 64  # training frames averaged (evenly spread); null = all
data_root: null     # an existing dense-view dataset folder; null = the `data` config (generated if absent)
out: null           # null = the Hydra run dir
overwrite: false    # true: write into a non-empty `out` (replacing its results); false refuses it
eval:
  max_scenes: null
  hull_resolution: 64
  hull_step: 0.5
  input_fraction: ${data.sample.input_fraction}
  input_size: ${data.sample.input_size}   # [H, W] of the preprocessed input (the training inputs' size)
  seed: 0
  lpips_trunk: null
  allow_random_lpips_trunk: false
  preview_scenes: 4
  resolution: null         # square side methods render and are scored at; null = the stored views' size
  controls: true           # input controls: score every method that reads its image also with a blank (white)
                           # input and with the same view of another held-out frame (shuffled); flag it
                           # input-blind when no real-minus-control PSNR / IoU / LPIPS interval clears zero
  control_methods: null     # methods that get the controls; null = every method that reads its image
