# Several GPUs / nodes with Lightning DDP: trainer=ddp trainer.devices=8 trainer.num_nodes=2
defaults:
  - default
accelerator: gpu
devices: -1
num_nodes: 1
strategy: ddp
precision: bf16-mixed      # ours (the paper does not give its precision)
sync_batchnorm: false
