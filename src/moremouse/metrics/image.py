"""Novel-view metrics: PSNR, SSIM, LPIPS, mask IoU: the fixed set of the paper's Table 1 (no registry
kind: evaluation always reports these four, by :data:`METRIC_KEYS`).

Each metric is ``fn(pred, target) -> (B,)`` per-image values on channel-last float images in [0,1]
(masks: (B,H,W) or (B,H,W,1)). Conventions:

* PSNR (torchmetrics, data_range 1): identical images give ``+inf``; means are taken as-is (so one
  perfect image makes the mean inf) and :func:`~moremouse.metrics.report.write_summary_json` writes
  a non-finite value as null with a reason.
* SSIM (torchmetrics, Gaussian window 11, σ 1.5, data_range 1): identical images give 1. Images must
  be at least 11 px per side.
* IoU: masks are binarised at 0.5; two empty masks give 1 (they agree perfectly).
"""

from __future__ import annotations

from typing import Dict, Optional, Sequence

import torch
from torch import Tensor

from ..perceptual.lpips_net import LpipsHandle


def _check_images(pred: Tensor, target: Tensor, who: str) -> None:
    if pred.shape != target.shape or pred.dim() != 4:
        raise ValueError(f"{who}: expected two (B,H,W,C) images of one shape, got {tuple(pred.shape)} and "
                         f"{tuple(target.shape)}")


def _bchw(x: Tensor) -> Tensor:
    return x.permute(0, 3, 1, 2).float()


def psnr(pred: Tensor, target: Tensor) -> Tensor:
    """(B,H,W,C) x2 -> (B,) PSNR in dB (data range 1)."""
    _check_images(pred, target, "psnr")
    from torchmetrics.functional.image import peak_signal_noise_ratio  # torchmetrics pulls in torchvision: slow

    return peak_signal_noise_ratio(_bchw(pred), _bchw(target), data_range=1.0, reduction="none", dim=(1, 2, 3))


def ssim(pred: Tensor, target: Tensor) -> Tensor:
    """(B,H,W,C) x2 -> (B,) SSIM."""
    _check_images(pred, target, "ssim")
    if min(pred.shape[1:3]) < 11:
        raise ValueError(f"ssim: images must be at least 11x11 (Gaussian window), got {tuple(pred.shape[1:3])}")
    from torchmetrics.functional.image import structural_similarity_index_measure

    out = structural_similarity_index_measure(_bchw(pred), _bchw(target), data_range=1.0, reduction="none")
    return out.reshape(-1)


def _mask(x: Tensor, who: str) -> Tensor:
    if x.dim() == 4 and x.shape[-1] == 1:
        x = x[..., 0]
    if x.dim() != 3:
        raise ValueError(f"{who}: masks must be (B,H,W) or (B,H,W,1), got {tuple(x.shape)}")
    return x > 0.5 if x.dtype != torch.bool else x


def mask_iou(pred_mask: Tensor, target_mask: Tensor) -> Tensor:
    """(B,H,W[,1]) x2 -> (B,) intersection over union of the binarised masks."""
    a, b = _mask(pred_mask, "iou"), _mask(target_mask, "iou")
    if a.shape != b.shape:
        raise ValueError(f"iou: mask shapes differ: {tuple(a.shape)} vs {tuple(b.shape)}")
    inter = (a & b).flatten(1).sum(1).double()
    union = (a | b).flatten(1).sum(1).double()
    return torch.where(union > 0, inter / union.clamp_min(1), torch.ones_like(union))


def lpips_distance(pred: Tensor, target: Tensor, handle: LpipsHandle) -> Tensor:
    """(B,H,W,3) x2 -> (B,) LPIPS-Alex (no gradients)."""
    _check_images(pred, target, "lpips")
    with torch.no_grad():
        return handle.distance(pred, target)


METRIC_KEYS = ("psnr", "ssim", "lpips", "iou")


def evaluate_images(pred: Tensor, target: Tensor, pred_mask: Optional[Tensor] = None,
                    target_mask: Optional[Tensor] = None, lpips: Optional[LpipsHandle] = None,
                    lpips_reason: str = "no LPIPS network given", chunk: int = 16) -> Dict:
    """Every Table-1 metric for a batch of rendered views.

    Args:
        pred, target: (B,H,W,3) images in [0,1].
        pred_mask, target_mask: (B,H,W[,1]) masks for IoU (e.g. rendered opacity vs visual-hull mask);
            IoU is None when either is missing.
        lpips: handle from :func:`moremouse.perceptual.lpips_or_reason`; None -> LPIPS None + reason.
        chunk: images per LPIPS / SSIM call (bounds memory).
    Returns:
        ``{"per_image": {key: list[float] | None}, "mean": {key: float | None},
        "lpips_status": str, "lpips_reason": str | None, "iou_reason": str | None, "count": B}``.
    """
    _check_images(pred, target, "evaluate_images")
    per: Dict[str, Optional[Tensor]] = {k: None for k in METRIC_KEYS}
    per["psnr"] = torch.cat([psnr(p, t) for p, t in zip(pred.split(chunk), target.split(chunk))])
    per["ssim"] = torch.cat([ssim(p, t) for p, t in zip(pred.split(chunk), target.split(chunk))])
    if lpips is not None:
        per["lpips"] = torch.cat([lpips_distance(p, t, lpips) for p, t in zip(pred.split(chunk), target.split(chunk))])
    iou_reason = None
    if pred_mask is not None and target_mask is not None:
        per["iou"] = mask_iou(pred_mask, target_mask)
        if per["iou"].shape[0] != pred.shape[0]:
            raise ValueError(f"evaluate_images: {per['iou'].shape[0]} masks for {pred.shape[0]} images")
    else:
        iou_reason = "no masks given"
    out = {
        "per_image": {k: (v.double().cpu().tolist() if v is not None else None) for k, v in per.items()},
        "mean": {k: (float(v.double().mean()) if v is not None else None) for k, v in per.items()},
        "lpips_status": lpips.status if lpips is not None else "unavailable",
        "lpips_reason": None if lpips is not None else lpips_reason,
        "iou_reason": iou_reason,
        "count": int(pred.shape[0]),
    }
    return out


class MetricSuite:
    """Accumulates :func:`evaluate_images` over batches; ``summary()`` gives the dataset means."""

    def __init__(self, lpips: Optional[LpipsHandle] = None, lpips_reason: str = "no LPIPS network given",
                 keys: Sequence[str] = METRIC_KEYS) -> None:
        unknown = set(keys) - set(METRIC_KEYS)
        if unknown:
            raise ValueError(f"MetricSuite: unknown metric keys {sorted(unknown)}; known {list(METRIC_KEYS)}")
        self.lpips, self.lpips_reason, self.keys = lpips, lpips_reason, list(keys)
        self.values: Dict[str, list] = {k: [] for k in self.keys}
        self.iou_reason: Optional[str] = None

    def update(self, pred: Tensor, target: Tensor, pred_mask: Optional[Tensor] = None,
               target_mask: Optional[Tensor] = None) -> Dict:
        res = evaluate_images(pred, target, pred_mask, target_mask, self.lpips if "lpips" in self.keys else None,
                              self.lpips_reason)
        for k in self.keys:
            vals = res["per_image"][k]
            if vals is not None:
                self.values[k].extend(vals)
        self.iou_reason = self.iou_reason or res["iou_reason"]
        return res

    def summary(self) -> Dict:
        """``{psnr, ssim, lpips, iou}`` means (None when never measured) + ``lpips_status``/reasons/count."""
        mean = {k: (float(torch.tensor(self.values[k], dtype=torch.float64).mean()) if self.values.get(k) else None)
                for k in METRIC_KEYS}
        return {**mean, "lpips_status": self.lpips.status if self.lpips is not None else "unavailable",
                "lpips_reason": None if self.lpips is not None else self.lpips_reason,
                "iou_reason": None if self.values.get("iou") else (self.iou_reason or "not measured"),
                "count": max((len(v) for v in self.values.values()), default=0)}


__all__ = ["psnr", "ssim", "mask_iou", "lpips_distance", "evaluate_images", "MetricSuite", "METRIC_KEYS"]
