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
model:
  field:
    embedding_channels: 3
