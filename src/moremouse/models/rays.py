"""Ray geometry and emission-absorption compositing for the NeRF renderer."""

from __future__ import annotations

from typing import Optional, Tuple

import torch
from torch import Tensor


def ray_sphere_intersect(origins: Tensor, dirs: Tensor, radius: float) -> Tuple[Tensor, Tensor, Tensor]:
    """Entry / exit distances of rays through the origin-centred sphere |x| = radius.

    Args:
        origins, dirs: (..., 3); dirs need not be unit (t is in units of |dir|).
    Returns:
        t_near (...), t_far (...), hit (...) bool. The entry is clamped to 0 for rays that start
        inside; rays that miss (or whose sphere lies behind them) get t_near = t_far = 0.
    """
    a = (dirs * dirs).sum(-1)
    b = (origins * dirs).sum(-1)
    c = (origins * origins).sum(-1) - radius * radius
    disc = b * b - a * c
    hit = (disc > 0) & (a > 0)
    root = torch.sqrt(disc.clamp_min(0))
    a_safe = torch.where(a > 0, a, torch.ones_like(a))
    t_near = ((-b - root) / a_safe).clamp_min(0)
    t_far = (-b + root) / a_safe
    hit = hit & (t_far > t_near)
    zero = torch.zeros_like(t_near)
    return torch.where(hit, t_near, zero), torch.where(hit, t_far, zero), hit


def sample_along_rays(t_near: Tensor, t_far: Tensor, num_samples: int, stratified: bool,
                      generator: Optional[torch.Generator] = None) -> Tuple[Tensor, Tensor]:
    """Split [t_near, t_far] into ``num_samples`` equal bins; one sample per bin.

    Stratified: uniform jitter inside each bin (training); otherwise bin midpoints (eval).
    Returns t (..., S) and bin lengths delta (..., S).
    """
    u = torch.arange(num_samples, device=t_near.device, dtype=t_near.dtype)
    if stratified:
        u = u + torch.rand(*t_near.shape, num_samples, device=t_near.device, dtype=t_near.dtype, generator=generator)
    else:
        u = u + 0.5
    span = (t_far - t_near).unsqueeze(-1)
    t = t_near.unsqueeze(-1) + span * (u / num_samples)
    return t, (span / num_samples).expand_as(t)


def composite_weights(sigma: Tensor, delta: Tensor) -> Tensor:
    """Volume-rendering weights w_i = T_i (1 - exp(-σ_i δ_i)), T_i = exp(-Σ_{j<i} σ_j δ_j).

    sigma, delta: (..., S) -> weights (..., S); Σ_i w_i = 1 - exp(-Σ σδ) is the opacity.
    """
    tau = sigma * delta
    excl = torch.cat([torch.zeros_like(tau[..., :1]), torch.cumsum(tau[..., :-1], -1)], -1)  # depth in front
    return torch.exp(-excl) * (1 - torch.exp(-tau))


def pixel_centers(index: Tensor, width: int) -> Tensor:
    """Flat row-major pixel indices (...) -> pixel-centre coordinates (..., 2) = (x + 0.5, y + 0.5),
    the ``pixels`` argument of the renderer. Gather targets with the same indices:
    ``target.view(V, H * W, C)[v, index[v]]``."""
    x = (index % width).to(torch.float32) + 0.5
    y = torch.div(index, width, rounding_mode="floor").to(torch.float32) + 0.5
    return torch.stack([x, y], -1)
