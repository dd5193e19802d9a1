# Embedded default: CPU, a few minutes.
defaults:
  - default
accelerator: cpu
devices: 1
max_steps: 2000       # optimisation steps of stage 1 (the NeRF stage)
check_val_every_n_epoch: null
val_check_interval: 250
log_every_n_steps: 10
