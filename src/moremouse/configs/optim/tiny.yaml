# CPU-sized schedule: the paper's shape (AdamW, warm-up, cosine) scaled to a few hundred steps.
lr: 4.0e-3            # 400-step screen on the tiny model: 5e-4 21.4 dB, 2e-3 22.4, 4e-3 22.9
weight_decay: 0.01
betas: [0.9, 0.99]
warmup_steps: 50
total_steps: null
min_lr_ratio: 0.05
