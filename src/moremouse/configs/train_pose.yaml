# moremouse-train-pose: the pose estimator (viewpoint, Ψ_l, 22 keypoints from one image; ours, not
# in the paper: docs/pose.md). It trains on renders of the same scene source as the dense-view data
# (body, pose_prior, data.generation), training third of the pose sequence only.
defaults:
  - _self_
  - paths: default
  - hydra: default
  - body: procedural
  - pose_prior: default
  - data: tiny

task_name: train_pose
out: null                    # null = the Hydra run dir
ckpt_path: null              # score this estimator instead of training one (a pose_estimator.pt, or `released`)
progress: true
estimator:                   # registry kind pose_estimator (moremouse-list pose_estimator)
  name: cnn
  width: 32                  # channels of the first of 4 stride-2 stages (doubled per stage)
  hidden: 256                # width of the two fully connected layers
  num_bins: 256              # viewpoint direction bins (Fibonacci lattice)
  sigma_deg: 8.0             # width of the soft direction labels
  theta_components: 16       # size of the θ basis (principal components of the training poses)
  inputs: rgb_mask           # rgb_mask | mask (the silhouette only)
bank:                        # the training renders (moremouse.pose.bank.BankSpec)
  max_frames: null           # null = every frame of the training third
  views_per_frame: 16        # uniform random sphere directions per frame
  render_size: 128           # render side before preprocessing
  input_size: 64             # preprocessed input side (the tiny network's)
  input_fraction: 0.75       # mask extent / input side, as data.sample.input_fraction
  seed: 0
extra_sources: []            # further pose sources rendered into the bank (their training thirds), e.g. the real
                             # DANNCE poses with rearing: [{pose_prior: {name: dannce}, max_frames: 40, views_per_frame: 64}]
train:                       # moremouse.pose.train.PoseTrainConfig
  steps: 4000               # the released estimator's setting
  batch_size: 32
  lr: 0.002
  weight_decay: 0.0001
  w_direction: 1.0
  w_roll: 1.0
  w_theta: 0.1
  w_keypoints: 1.0           # keypoint L1 in units of 10 mm
  roll_deg: 20.0             # random roll of the input (±, uniform)
  color_gain: 0.3            # random per-channel gain of the animal (±)
  gamma: 0.3                 # random gamma of the animal (log ±)
  seed: 0
  log_every: 250
eval:                        # held-out scoring (moremouse.pose.run.PoseEvalConfig)
  max_frames: 48             # evaluation frames (last third of the sequence)
  sphere_views: 4            # random sphere directions per frame, beside the 4 evaluation views
  silhouette_fit_every: 4    # silhouette_fit reference on every 4th frame (0 = skip)
  seed: 1
