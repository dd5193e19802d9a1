"""Dense-view targets at a render resolution, shared by training and evaluation (a neutral home:
evaluation must not import the training systems)."""

from __future__ import annotations

from typing import Dict, Optional

import torch.nn.functional as F
from torch import Tensor

#: target_<field> of a dense-view sample -> key the loss terms read.
TARGET_KEYS = {"rgb": "rgb", "mask": "mask", "depth": "depth", "embedding": "embedding", "normal": "normal"}


def resize_targets(batch: Dict[str, Tensor], resolution: Optional[int]) -> Dict[str, Tensor]:
    """target_* (B,V,H,W,C) -> {rgb, mask, depth, embedding, normal} at ``resolution``².

    Colours and masks are area-averaged; depth is averaged over covered pixels only (mask-weighted)
    so silhouettes do not blend object depth with the empty background's zeros.
    """
    out = {}
    mask = batch["target_mask"]
    b, v, h, w, _ = mask.shape
    size = resolution or h

    def area(x: Tensor) -> Tensor:
        if size == h and size == w:
            return x
        y = F.interpolate(x.reshape(b * v, h, w, -1).permute(0, 3, 1, 2), size=(size, size), mode="area")
        return y.permute(0, 2, 3, 1).reshape(b, v, size, size, -1)

    m = area(mask)
    for field, key in TARGET_KEYS.items():
        name = f"target_{field}"
        if name not in batch:
            continue
        if field == "depth":
            out[key] = area(batch[name] * mask) / m.clamp_min(1e-6) * (m > 1e-6)
        elif field == "mask":
            out[key] = m
        else:
            out[key] = area(batch[name])
    return out


__all__ = ["TARGET_KEYS", "resize_targets"]
