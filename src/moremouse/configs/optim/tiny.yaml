# CPU-sized schedule: the paper's shape (AdamW, warm-up, cosine) scaled to a few hundred steps.
lr: 2.0e-3
weight_decay: 0.01
betas: [0.9, 0.99]
warmup_steps: 50
total_steps: null
min_lr_ratio: 0.05
