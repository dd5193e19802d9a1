# The objective of the embedded-default (CPU) experiments: the paper's terms and weights with three
# changes, each measured on the tiny model (held-out PSNR / SSIM / IoU of 1000-1500-step screens):
# - LPIPS off: its ImageNet AlexNet trunk cannot be downloaded here (recorded in eval/summary.*).
#   With alexnet-owt-7be5be79.pth in the torch hub cache (or $MOREMOUSE_LPIPS_TRUNK) set
#   loss.terms.lpips.weight=1.0 for the paper objective (model.patch_size makes it trainable).
# - λ_mask 3.0 instead of 0.3: on the tiny model the silhouette term keeps empty space empty.
#   1000 steps, PSNR / IoU: 0.3 (lr 2e-3) 23.97 / 0.679; lr 4e-3: 1.0 24.31 / 0.717,
#   3.0 24.60 / 0.732, 10.0 24.74 / 0.737.
# - a D-SSIM term (registered `ssim`, not in the paper) on the 32² training patches, standing in for
#   LPIPS as the structural term: without it the unobservable tail pose became a translucent haze
#   that SSIM punishes (1500 steps: no ssim 24.66 / 0.9465 / 0.733; weight 0.2 25.09 / 0.9560 / 0.736).
defaults:
  - paper
  - _self_

terms:
  lpips:
    weight: 0.0
  mask_bce:
    weight: 3.0
  ssim:
    weight: 0.2
