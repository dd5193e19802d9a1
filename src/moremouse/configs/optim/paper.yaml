# Paper: AdamW, lr 1e-5, cosine annealing, 3000 warm-up steps. Weight decay and betas are ours.
lr: 1.0e-5
weight_decay: 0.05         # ours (not in the paper; torch's AdamW default is 0.01)
betas: [0.9, 0.95]         # ours (not in the paper; torch's default is (0.9, 0.999))
warmup_steps: 3000
total_steps: null          # null = trainer.max_steps
min_lr_ratio: 0.0
