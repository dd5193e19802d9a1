# The objective of the embedded-default (CPU) experiments: the paper's terms and weights with three
# changes, each measured on the tiny model (held-out PSNR / SSIM / IoU of 1000-1500-step screens):
# - LPIPS off: its ImageNet AlexNet trunk cannot be downloaded here (recorded in eval/summary.*).
#   With alexnet-owt-7be5be79.pth in the torch hub cache (or $MOREMOUSE_LPIPS_TRUNK) set
#   loss.terms.lpips.weight=1.0 for the paper objective (model.patch_size makes it trainable).
# - λ_mask 3.0 instead of 0.3: on the tiny model the silhouette term keeps empty space empty.
#   1000 steps, PSNR / IoU: 0.3 (lr 2e-3) 23.97 / 0.679; lr 4e-3: 1.0 24.31 / 0.717,
#   3.0 24.60 / 0.732, 10.0 24.74 / 0.737.
# - a D-SSIM term (registered `ssim`, 1 - SSIM, not in the paper) on the 32² training patches,
#   standing in for LPIPS as the structural term: without one the unobservable tail pose became a
#   translucent haze that SSIM punishes. 1500 steps, 16 held-out frames (template 24.20 / 0.9527 /
#   0.690): scattered rays, no ssim 24.66 / 0.9465 / 0.733 (+ opacity_entropy 1.0: 24.91 / 0.9490 /
#   0.736; 3.0: 25.02 / 0.9522 / 0.744); patches + ssim 0.2: 25.09 / 0.9560 / 0.736, 0.5: 25.17 /
#   0.9560 / 0.738, 1.0: 25.25 / 0.9571 / 0.736. On 48 frames (template 23.90 / 0.9485 / 0.685):
#   ssim 1.0 24.85 / 0.9527 / 0.731, 2.0 24.86 / 0.9524 / 0.734.
defaults:
  - paper
  - _self_

terms:
  lpips:
    weight: 0.0
  mask_bce:
    weight: 3.0
  ssim:
    weight: 1.0
  surface_color:     # ours, not in the paper: the field's colour (RGB + embedding) at 2048 target-surface
    weight: 1.0      # points per scene, lifted from the target depth (loss `surface_color`)
    samples: 2048
