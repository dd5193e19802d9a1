# moremouse-eval-real: a checkpoint on the six real views of markerless_mouse_1 frame 0 (docs/evaluation.md).
defaults:
  - _self_
  - paths: default
  - hydra: default

task_name: eval_real
ckpt_path: null             # a moremouse-train checkpoint, e.g. RUN/checkpoints/last.ckpt
ckpt: null                  # deprecated alias of ckpt_path
out: null                   # null = the Hydra run dir (never inside the assets)
assets_dir: ${paths.assets_dir}   # folder holding real/ and mammal_mouse/; null = ../shared/assets lookup
real:
  input_fraction: null      # null = the checkpoint run's data.sample.input_fraction (RUN/config.yaml), else 0.75
  input_size: null          # [H, W]; null = the run's data.sample.input_size, else the encoder's image_size²
  mask_input: true          # composite the tile over the (white) background with the fit mask, as training inputs are renders on white
  render_scale: 0.25        # renders and scored masks at this fraction of the 640x569 tiles (160x142)
  canonical: body_axis      # world-frame models: body_axis (heading + pitch: un-rears the mouse, as the data drop the global pose) | heading (yaw only)
  device: cpu
  viewpoint: estimate       # estimate: also place the animal by the pose estimate (per-view viewpoint, keypoint and reprojection errors, IoU next to the fit-placement oracle) | given: the fit placement only
  pose_estimator: null      # a moremouse-train-pose checkpoint; null = the released one (moremouse.weights)
