"""Pixel loss terms of the MoReMouse objective (supplementary, "More Details about MoReMouse Training").

Every term is an ``nn.Module`` called as ``term(pred, target) -> scalar``, where ``pred`` is the
network's output dict (channel-last ``rgb`` (B,H,W,3), optional ``embedding`` (B,H,W,E),
``opacity`` (B,H,W,1), ``depth`` (B,H,W,1)) and ``target`` the batch (``rgb``, ``mask``, ``depth``,
``embedding``). Weights live in :class:`~moremouse.losses.composite.CompositeLoss`, not here.
"""

from __future__ import annotations

from typing import Dict, Sequence

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from ..errors import ConfigError
from ..registry import register

Batch = Dict[str, Tensor]


def _get(d: Batch, key: str, who: str, side: str) -> Tensor:
    if key not in d or d[key] is None:
        raise ConfigError(f"loss {who!r} needs {side}[{key!r}]; {side} has keys {sorted(d)}")
    return d[key]


def _same_shape(a: Tensor, b: Tensor, who: str, key: str) -> None:
    if a.shape != b.shape:
        raise ValueError(f"loss {who!r}: pred[{key!r}] {tuple(a.shape)} and target[{key!r}] {tuple(b.shape)} differ")


@register("loss", "mse")
class MSELoss(nn.Module):
    """Mean squared error on RGB and (when present in both dicts) the geodesic-embedding channels.

    L = Σ_c mean((pred[c] - target[c])²) over the channel groups ``channels``; a group other than
    ``rgb`` is skipped when either side lacks it (so the no-embedding ablation and the embedding
    model share one config shape).
    """

    def __init__(self, channels: Sequence[str] = ("rgb", "embedding")) -> None:
        super().__init__()
        if not channels:
            raise ConfigError("loss 'mse': channels must name at least one image key (e.g. [rgb])")
        self.channels = list(channels)

    def forward(self, pred: Batch, target: Batch) -> Tensor:
        total = None
        for key in self.channels:
            if key != "rgb" and (pred.get(key) is None or target.get(key) is None):
                continue
            p, t = _get(pred, key, "mse", "pred"), _get(target, key, "mse", "target")
            _same_shape(p, t, "mse", key)
            term = F.mse_loss(p, t)
            total = term if total is None else total + term
        if total is None:
            raise ConfigError(f"loss 'mse': none of the channels {self.channels} is present in both pred "
                              f"({sorted(pred)}) and target ({sorted(target)})")
        return total


@register("loss", "surface_color")
class SurfaceColorLoss(nn.Module):
    """Colour of the field at the true surface (not in the paper; a training aid of the CPU
    configs). The system lifts ``samples`` random foreground pixels of the target views onto the
    surface with the target depth and queries the field's features head there (no volume
    rendering): L = mean((c(x) - c*)²) over those points and the RGB (+ embedding) channels.

    Why: a volume-rendered pixel's colour is a weighted mean of the field's colour along the ray,
    so while the geometry is still fuzzy, per-pixel colour errors reach the field spread over many
    samples; this term gives the colour head a direct, dense signal at the surface (measured in
    docs/results.md). The system fills ``pred["surface_features"]`` / ``target["surface_features"]``
    (B, n, 3 + E) when a term of this kind is in the objective (:attr:`surface_samples`)."""

    def __init__(self, samples: int = 2048) -> None:
        super().__init__()
        if int(samples) < 1:
            raise ConfigError(f"loss 'surface_color': samples must be >= 1, got {samples}")
        self.surface_samples = int(samples)

    def forward(self, pred: Batch, target: Batch) -> Tensor:
        p = _get(pred, "surface_features", "surface_color", "pred")
        t = _get(target, "surface_features", "surface_color", "target")
        _same_shape(p, t, "surface_color", "surface_features")
        return F.mse_loss(p, t)


@register("loss", "smooth_l1")
class SmoothL1Loss(nn.Module):
    """Smooth-L1 (Huber / β) on RGB. The paper gives no β; the default is torch's 1.0, which on RGB in
    [0, 1] equals 0.5·MSE (every error is below β); ``loss/paper.yaml`` sets β = 0.05 (ours), so errors
    above it are penalised linearly ("penalizes large RGB discrepancies", paper supplementary)."""

    def __init__(self, beta: float = 1.0, key: str = "rgb") -> None:
        super().__init__()
        self.beta, self.key = float(beta), key

    def forward(self, pred: Batch, target: Batch) -> Tensor:
        p, t = _get(pred, self.key, "smooth_l1", "pred"), _get(target, self.key, "smooth_l1", "target")
        _same_shape(p, t, "smooth_l1", self.key)
        return F.smooth_l1_loss(p, t, beta=self.beta)


@register("loss", "depth")
class DepthLoss(nn.Module):
    """Depth error inside the ground-truth mask only.

    L = Σ_{mask} |d̂ - d|^p / max(Σ mask, 1), p = 1 (``norm: l1``) or 2 (``norm: mse``). Background pixels
    carry no depth, so they must not contribute; an all-background batch gives 0 (with a graph).
    """

    def __init__(self, norm: str = "l1", mask_threshold: float = 0.5) -> None:
        super().__init__()
        if norm not in ("l1", "mse"):
            raise ConfigError(f"loss 'depth': norm must be 'l1' or 'mse', got {norm!r}")
        self.norm, self.mask_threshold = norm, float(mask_threshold)

    def forward(self, pred: Batch, target: Batch) -> Tensor:
        p, t = _get(pred, "depth", "depth", "pred"), _get(target, "depth", "depth", "target")
        m = _get(target, "mask", "depth", "target")
        _same_shape(p, t, "depth", "depth")
        if m.shape != t.shape:
            raise ValueError(f"loss 'depth': target mask {tuple(m.shape)} must match depth {tuple(t.shape)}")
        inside = m > self.mask_threshold
        diff = p - torch.where(inside, t, torch.zeros_like(t))  # inf/NaN background depth never leaks in
        err = diff.abs() if self.norm == "l1" else diff * diff
        return torch.where(inside, err, torch.zeros_like(err)).sum() / inside.sum().clamp_min(1).to(err.dtype)


class _OpacityTerm(nn.Module):
    """Base of the terms on rendered opacity: ``eps`` in (0, 0.5) clamps it away from exactly 0/1."""

    key = "opacity term"

    def __init__(self, eps: float = 1e-4) -> None:
        super().__init__()
        if not 0 < eps < 0.5:
            raise ConfigError(f"loss {self.key!r}: eps must be in (0, 0.5), got {eps}")
        self.eps = float(eps)


@register("loss", "mask_bce")
class MaskBCELoss(_OpacityTerm):
    """Binary cross-entropy between the rendered opacity and the ground-truth mask.

    Opacity is clamped to [eps, 1-eps] first: volume-rendered opacity reaches exactly 0/1, where
    log() would give inf and NaN gradients.
    """

    key = "mask_bce"

    def forward(self, pred: Batch, target: Batch) -> Tensor:
        o, m = _get(pred, "opacity", "mask_bce", "pred"), _get(target, "mask", "mask_bce", "target")
        if o.shape != m.shape:
            raise ValueError(f"loss 'mask_bce': opacity {tuple(o.shape)} and mask {tuple(m.shape)} differ")
        # written out rather than F.binary_cross_entropy, which autocast refuses
        o = o.float().clamp(self.eps, 1.0 - self.eps)
        m = m.float().clamp(0.0, 1.0)
        return -(m * torch.log(o) + (1.0 - m) * torch.log1p(-o)).mean()


@register("loss", "opacity_entropy")
class OpacityEntropyLoss(_OpacityTerm):
    """Binary entropy of the rendered opacity, H(o) = -o log o - (1-o) log(1-o), averaged.

    Not in the paper. It needs no target: it pushes every ray to be either empty
    or solid, so where the network is unsure whether thin parts (the tail) are present it stops
    rendering a translucent average.
    """

    key = "opacity_entropy"

    def forward(self, pred: Batch, target: Batch) -> Tensor:
        o = _get(pred, "opacity", "opacity_entropy", "pred").float().clamp(self.eps, 1.0 - self.eps)
        return -(o * torch.log(o) + (1.0 - o) * torch.log1p(-o)).mean()


__all__ = ["MSELoss", "SmoothL1Loss", "DepthLoss", "MaskBCELoss", "OpacityEntropyLoss"]
