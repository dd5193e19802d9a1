# The `eval` group: the held-out evaluation of moremouse-eval and of moremouse-train's final
# evaluation (train uses eval/train.yaml: these values, controls for the final stage and retrieval only).
# Schema: moremouse.evaluation.runner.EvalConfig (unknown keys are refused).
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
controls: true           # input controls: score every method that reads its image also with a blank (white)
                         # input and with the same view of another held-out frame (shuffled); flag it
                         # input-blind when no real-minus-control PSNR / IoU / LPIPS interval clears zero
control_methods: null    # methods that get the controls; null = every method that reads its image
embedding_scores: true   # methods that render an embedding: its PSNR inside the ground-truth mask and the
                         # correspondence error in mm (nearest vertex in embedding space vs the true surface point)
