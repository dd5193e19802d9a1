# Several GPUs / nodes with Lightning DDP: trainer=ddp trainer.devices=8 trainer.num_nodes=2
defaults:
  - default
accelerator: gpu
devices: -1
num_nodes: 1
strategy: ddp_find_unused_parameters_true  # the NeRF stage never uses the deformation head (the DMTet
                           # stage does): plain ddp stops at step 2 on its unused parameters
precision: bf16-mixed      # ours (the paper does not give its precision)
sync_batchnorm: false
