# @package _global_
# MoReMouse with geodesic surface embeddings as extra colour channels (the paper's full model).
# On its own this trains the embedded default (procedural mouse, tiny model, CPU, minutes).
# Paper scale: experiment=paper_full.
experiment_name: full
loss:
  terms:
    # The ImageNet AlexNet trunk of LPIPS cannot be downloaded here: the embedded default trains
    # without the LPIPS term (recorded in eval/summary.*). Put alexnet-owt-7be5be79.pth in the torch
    # hub cache (or $MOREMOUSE_LPIPS_TRUNK) and set loss.terms.lpips.weight=1.0 for the paper objective.
    lpips:
      weight: 0.0
    mask_bce:
      weight: 3.0   # paper 0.3. On the tiny model the silhouette term is what keeps empty space
                    # empty. 1000-step screens, held-out PSNR / IoU: 0.3 (lr 2e-3) 23.97 / 0.679;
                    # lr 4e-3: 1.0 -> 24.31 / 0.717, 3.0 -> 24.60 / 0.732, 10.0 -> 24.74 / 0.737
model:
  field:
    embedding_channels: 3
