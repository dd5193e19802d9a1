"""Brute-force reference rasteriser: every pixel × every Gaussian, no tiles (tests and benchmarks).

Same rules as the tiled renderer (projection, 3σ-square support, alpha clamps, early stop at
T < 1e-4), written as directly as possible; memory is O(B · H · W · N).
"""

from __future__ import annotations

from typing import Dict, Optional

import torch
from torch import Tensor

from .composite import ALPHA_MIN, T_MIN
from .projection import EPS2D, covariance_3d, project_gaussians
from .rasterize import composite_background


def rasterize_bruteforce(means: Tensor, quats: Tensor, scales: Tensor, opacities: Tensor, colors: Tensor,
                         viewmats: Tensor, Ks: Tensor, width: int, height: int, near: float = 0.01,
                         far: float = 1e10, backgrounds: Optional[Tensor] = None, alpha_max: float = 0.99,
                         eps2d: float = EPS2D, antialiased: bool = False) -> Dict[str, Tensor]:
    """Same signature and outputs (colors, alpha, depth) as :func:`rasterize_torch`."""
    proj = project_gaussians(means, covariance_3d(quats, scales), viewmats, Ks, width, height, near, far, eps2d)
    ys, xs = torch.meshgrid(torch.arange(height, dtype=means.dtype) + 0.5,
                            torch.arange(width, dtype=means.dtype) + 0.5, indexing="ij")
    pix = torch.stack([xs.reshape(-1), ys.reshape(-1)], -1).to(means.device)  # (P,2)
    outs, accs, deps = [], [], []
    for b in range(viewmats.shape[0]):
        vis = proj.visible[b]
        order = torch.argsort(proj.depths[b].detach().masked_fill(~vis, float("inf")), stable=True)
        order = order[vis[order]]
        m, con, r = proj.means2d[b, order], proj.conics[b, order], proj.radii[b, order].to(means.dtype)
        d = pix[:, None, :] - m[None]  # (P,N,2)
        power = 0.5 * (con[:, 0] * d[..., 0] ** 2 + con[:, 2] * d[..., 1] ** 2) + con[:, 1] * d[..., 0] * d[..., 1]
        op = opacities[order] * proj.compensation[b, order] if antialiased else opacities[order]
        alpha = (op * torch.exp(-power)).clamp_max(alpha_max)
        keep = (alpha >= ALPHA_MIN) & (d[..., 0].abs() <= r) & (d[..., 1].abs() <= r)
        alpha = torch.where(keep, alpha, torch.zeros_like(alpha))
        one = torch.ones_like(alpha[:, :1])
        t_after = torch.cumprod(1 - alpha, -1)
        t_before = torch.cat([one, t_after[:, :-1]], -1)
        w = torch.where(t_after > T_MIN, alpha * t_before, torch.zeros_like(alpha))
        outs.append(w @ colors[order])
        accs.append(w.sum(-1, keepdim=True))
        deps.append(w @ proj.depths[b, order][:, None])
    shape = (viewmats.shape[0], height, width, -1)
    alpha = torch.stack(accs).reshape(shape)
    depth = torch.stack(deps).reshape(shape) / alpha.clamp_min(1e-10)
    rgb = composite_background(torch.stack(outs).reshape(shape), alpha, backgrounds)
    return {"colors": rgb, "alpha": alpha, "depth": depth}
