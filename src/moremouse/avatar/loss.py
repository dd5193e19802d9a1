"""The avatar's training objective (paper Sec. "Avatar Training"):

    L = L1(I, Î) + λ_SSIM (1 − SSIM(I, Î)) + λ_LPIPS LPIPS(I, Î) + λ_TV TV(maps)   [+ ours below]

with λ_SSIM = 0.2 and λ_LPIPS = 0.1 (the paper's values). The paper uses "Total Variation (TV) loss
to enforce point smoothness" without giving its weight or which maps: ``tv`` (ours: 0.01 in the
configs) applies to every predicted map, on neighbouring texel pairs that are both inside the atlas.
LPIPS enters only with the real ImageNet AlexNet trunk; without it the term is absent and
:attr:`AvatarLoss.lpips_status` says why (it is written into the run's results). Non-paper terms,
off with weight 0: ``offset`` (mean squared Δμ in mm², keeps the Gaussians near the surface) and
``mask`` (L1 between the rendered opacity and the capture's mask).
"""

from __future__ import annotations

from typing import Dict, Optional, Tuple

import torch
from torch import Tensor, nn

from ..metrics.image import ssim

PAPER_WEIGHTS = {"l1": 1.0, "ssim": 0.2, "lpips": 0.1}


def masked_tv(maps: Dict[str, Tensor], valid: Tensor) -> Tensor:
    """Mean absolute difference of horizontally / vertically adjacent texels, both valid.

    Args:
        maps: {name: (B,C,U,U)}; valid: (U,U) bool.
    """
    vh = (valid[:, 1:] & valid[:, :-1]).to(torch.float32)
    vv = (valid[1:, :] & valid[:-1, :]).to(torch.float32)
    total, count = 0.0, 0.0
    for m in maps.values():
        dh = (m[..., :, 1:] - m[..., :, :-1]).abs() * vh
        dv = (m[..., 1:, :] - m[..., :-1, :]).abs() * vv
        total = total + dh.sum() + dv.sum()
        count = count + m.shape[0] * m.shape[1] * (vh.sum() + vv.sum())
    return total / max(float(count), 1.0)


class AvatarLoss(nn.Module):
    """Args: weights l1, ssim, lpips, tv, offset, mask; lpips_trunk: path of the AlexNet trunk (None: the
    torch hub cache / ``$MOREMOUSE_LPIPS_TRUNK``)."""

    def __init__(self, l1: float = 1.0, ssim: float = 0.2, lpips: float = 0.1, tv: float = 0.01,
                 offset: float = 0.0, mask: float = 0.0, lpips_trunk: Optional[str] = None) -> None:
        super().__init__()
        self.weights = {"l1": float(l1), "ssim": float(ssim), "lpips": float(lpips), "tv": float(tv),
                        "offset": float(offset), "mask": float(mask)}
        self.lpips_status = "not in objective (weight 0)"
        self._lpips = None
        if self.weights["lpips"] > 0:
            from ..perceptual.lpips_net import STATUS_IMAGENET, lpips_or_reason

            handle, status = lpips_or_reason(lpips_trunk, allow_random_trunk=False)
            if handle is not None and status == STATUS_IMAGENET:
                self.__dict__["_lpips"] = handle  # frozen, kept out of the state dict
                self.lpips_status = status
            else:
                self.lpips_status = f"absent: {status}"

    @property
    def active_weights(self) -> Dict[str, float]:
        w = dict(self.weights)
        if self._lpips is None:
            w["lpips"] = 0.0
        return w

    def forward(self, pred: Dict[str, Tensor], target: Dict[str, Tensor], gauss: Dict[str, Tensor]) \
            -> Tuple[Tensor, Dict[str, Tensor]]:
        """pred/target: rgb (V,H,W,3) [+ mask (V,H,W,1)]; gauss: :meth:`AGAMAvatar.forward` output.
        Returns (total, {term: value})."""
        w = self.active_weights
        p, t = pred["rgb"], target["rgb"]
        terms = {"l1": (p - t).abs().mean()}
        if w["ssim"] > 0:
            terms["ssim"] = 1.0 - ssim(p.clamp(0, 1), t).mean()
        if w["lpips"] > 0:
            terms["lpips"] = self._lpips.distance(p.clamp(0, 1), t).mean()
        if w["tv"] > 0:
            terms["tv"] = masked_tv(gauss["maps"], gauss["valid"])
        if w["offset"] > 0:
            terms["offset"] = gauss["offsets"].pow(2).sum(-1).mean()
        if w["mask"] > 0 and "mask" in target:
            terms["mask"] = (pred["mask"] - target["mask"]).abs().mean()
        total = sum(w[k] * v for k, v in terms.items())
        return total, terms


__all__ = ["AvatarLoss", "PAPER_WEIGHTS", "masked_tv"]
