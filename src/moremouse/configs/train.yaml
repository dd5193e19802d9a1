# moremouse-train: the primary config. Experiments (configs/experiment/*.yaml) override it.
defaults:
  - _self_
  - paths: default
  - hydra: default
  - body: procedural
  - pose_prior: default
  - data: tiny
  - scene_source: null       # scene_source=agam: render the dense-view data from a trained avatar
  - model: tiny
  - loss: paper
  - optim: tiny
  - trainer: tiny
  - stage2: tiny
  - eval: train              # configs/eval/: one group shared with moremouse-eval
  - logger: csv
  - experiment: null

task_name: train
experiment_name: custom
seed: 42
system: moremouse          # registry kind "system"
fg_ray_fraction: 0.5       # ray-subset training: share of rays (patch centres) drawn from the target silhouettes
ckpt_path: null            # a checkpoint of a previous run: resume it (optimizer, scheduler, step, RNG)
checkpoint:
  every_n_steps: 250
  keep: -1                 # keep every periodic checkpoint (+ last.ckpt)
final_eval: true           # evaluate on the held-out frames after training
eval_viewpoint: estimate   # final evaluation's main row: estimate = the input camera's orientation in the animal's
                           # frame comes from the pose estimator (moremouse.pose), the protocol's true camera is
                           # an extra ORACLE row (moremouse_given_camera) | given = the true camera only
pose_estimator: null       # a moremouse-train-pose checkpoint; null = the released one (moremouse.weights)
eval_baselines: [template, mean_target, retrieval, retrieval_oracle] # references evaluated beside the model:
                           # the rest-pose template and the per-camera mean ground truth of training frames
                           # (input-blind), the nearest training pose to the input mask (with its input controls,
                           # eval/train.yaml) and the ORACLE training pose for the true target masks (docs/methods.md)
