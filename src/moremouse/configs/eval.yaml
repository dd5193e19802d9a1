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
viewpoint: estimate # ckpt_path's row: estimate = input-camera orientation from the pose estimator (+ an ORACLE row
                    # moremouse_given_camera with the true camera) | given = the true camera only
pose_estimator: null # a moremouse-train-pose checkpoint; null = the released one (moremouse.weights)
methods:            # label -> {name: <baseline registry key>, ...constructor args}
  template:         # rest-pose body model: ignores the image
    name: template
  mean_target:      # per camera, the mean ground truth of training frames: the best constant prediction
    name: mean_target
    num_frames: 64  # training frames averaged (evenly spread); null = all
  retrieval:        # nearest training pose: every training pose's silhouette in the input camera, the best mask IoU
    name: retrieval # with the input mask (ties: lowest frame) rendered in the targets; reads the mask (docs/methods.md)
  retrieval_oracle: # ORACLE: the training pose of the best mean IoU with the TRUE target masks (reads the ground
    name: retrieval_oracle # truth, not the image): the bound of any pose lookup
  silhouette_fit:   # the body's rest shape fitted to the input mask in the input camera (global pose, scale,
    name: silhouette_fit # spine / neck / tail bends; docs/silhouette_fit.md): reads the mask only
real:               # the real-data protocol (paper Table A1) on a calibrated multi-view capture
  enabled: true     # false: synthetic held-out set only. With capture null and no real assets it is skipped (one warning)
  capture: null     # capture folder (docs/capture_format.md); null = markerless_mouse_1 frame 0 from the real assets,
                    # imported into the user cache (6 views, masks = the MAMMAL fit projected through the DANNCE calibration)
  frames: null      # frame numbers; null = every complete frame
  cameras: null     # camera names or indices; null = all
  max_items: null   # (frame, input camera) items scored; null = all
  segmenter: null   # {name: <segmenter key>, ...} to segment the images; null = the capture's own masks
  resolution: 128   # side of the mouse-centred target crops (methods render straight into the crop cameras)
  crop_fraction: 0.75 # mask bounding extent / crop side (the inputs' normalisation)
  placement: auto   # capture world -> scene frame: params (inverse global pose) | fit_axis (from fitted MAMMAL
                    # vertices) | none (capture axes) | auto (the first the frame supports)
  canonical: body_axis # fit_axis: body_axis (heading + pitch) | heading (yaw only)
  controls: true    # blank and shuffled inputs for the methods that read their image
  preview_items: 6  # items in qualitative.png
  extra: {}         # recorded with the results
data_root: null     # an existing dense-view dataset folder; null = the `data` config (generated if absent)
out: null           # null = the Hydra run dir
overwrite: false    # true: write into a non-empty `out` (replacing its results); false refuses it
