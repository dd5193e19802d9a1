# MoReMouse training objective (supplementary "More Details about MoReMouse Training"):
#   L = λ_mse L_MSE + λ_depth L_depth + λ_smoothL1 L_smoothL1 + λ_mask L_mask + λ_LPIPS L_LPIPS
# with the λ of the hyper-parameter table. MSE covers RGB and the geodesic-embedding channels.
terms:
  mse:
    weight: 1.0
    channels: [rgb, embedding]
  lpips:
    weight: 1.0
    trunk: null                # torchvision alexnet-owt-7be5be79.pth; null = $MOREMOUSE_LPIPS_TRUNK or torch hub cache
    allow_random_trunk: false  # true = seeded random AlexNet trunk (loud warning, status recorded in results)
  mask_bce:
    weight: 0.3
    eps: 1.0e-4
  smooth_l1:
    weight: 0.2
    beta: 0.05                 # ours (the paper gives no β): errors above 0.05 (13/255) are penalised linearly,
                               # so the term weighs large RGB discrepancies as the paper says. torch's
                               # β = 1 on RGB in [0, 1] is exactly 0.5·MSE (a second, smaller MSE term)
  depth:
    weight: 0.2
    norm: l1                   # paper does not say L1 or L2; inside the GT mask only
