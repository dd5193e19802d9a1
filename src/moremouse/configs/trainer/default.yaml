# Lightning Trainer arguments (passed as-is). CPU by default; see gpu.yaml / ddp.yaml.
accelerator: auto
devices: 1
max_steps: 1000
max_epochs: -1
precision: 32-true
gradient_clip_val: 1.0     # ours (the paper gives no gradient clipping)
log_every_n_steps: 10
val_check_interval: null
check_val_every_n_epoch: 1
num_sanity_val_steps: 0
enable_progress_bar: true
deterministic: false
