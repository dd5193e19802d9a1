# Embedded default: CPU, a few minutes.
defaults:
  - default
accelerator: cpu
devices: 1
max_steps: 1500       # 1000 -> 1500 steps: +0.33 dB held-out PSNR (lr 4e-3, mask weight 1)
check_val_every_n_epoch: null
val_check_interval: 250
log_every_n_steps: 10
