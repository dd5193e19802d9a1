# moremouse-train: the primary config. Experiments (configs/experiment/*.yaml) override it.
defaults:
  - _self_
  - paths: default
  - hydra: default
  - body: procedural
  - pose_prior: default
  - data: tiny
  - model: tiny
  - loss: paper
  - optim: tiny
  - trainer: tiny
  - stage2: tiny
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
eval_baselines: [template, mean_target] # input-blind references evaluated beside the model: the rest-pose
                           # template and the per-camera mean ground truth of training frames
eval:
  max_scenes: null         # null = all evaluation frames
  hull_resolution: 64
  hull_step: 0.5
  input_fraction: ${data.sample.input_fraction}
  input_size: ${data.sample.input_size}   # [H, W] of the preprocessed input (the training inputs' size)
  seed: 0
  lpips_trunk: null        # torchvision alexnet-owt-7be5be79.pth; null = $MOREMOUSE_LPIPS_TRUNK / torch hub cache
  allow_random_lpips_trunk: false
  preview_scenes: 4
  resolution: null         # square side methods render and are scored at; null = the stored views' size
  controls: true           # input controls: score the model (every method that reads its image) also with a
                           # blank (white) input and with the same view of another held-out frame (shuffled);
                           # flag it input-blind when no real-minus-control PSNR / IoU / LPIPS interval clears zero
  control_methods: [moremouse] # which methods get the controls: the final stage (with two stages the
                           # stage-1 NeRF row, moremouse_nerf, is scored without them); null = all
