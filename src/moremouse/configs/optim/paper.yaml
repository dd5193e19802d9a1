# Paper: AdamW, lr 1e-5, cosine annealing, 3000 warm-up steps.
lr: 1.0e-5
weight_decay: 0.05
betas: [0.9, 0.95]
warmup_steps: 3000
total_steps: null          # null = trainer.max_steps
min_lr_ratio: 0.0
