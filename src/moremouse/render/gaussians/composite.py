"""Front-to-back alpha compositing of one chunk of tiles, with a hand-written backward.

Autograd through the (tiles × pixels × slots) tensors would keep ~10 of them alive per chunk until
the backward pass; this Function keeps only its (tiles × slots) inputs and recomputes the rest, so
memory stays bounded by one chunk.

Per pixel p and depth-ordered slot k (3DGS rules):
    power_k = ½ a dx² + ½ c dy² + b dx dy,  d = p - μ_k  (conics are positive definite, power ≥ 0)
    slots with |dx| or |dy| > radius_k (the 3σ square) are skipped
    α_k = min(alpha_max, o_k exp(-power_k)); skipped (α_k = 0) if o_k exp(-power_k) < 1/255
    T_k = Π_{j<k} (1 - α_j);  slot k is composited only while T_k (1 - α_k) > 1e-4 (early stop)
    w_k = α_k T_k,  out = Σ_k w_k f_k,  acc = Σ_k w_k

A tile's pixels form a grid, so terms that depend on one pixel coordinate only are computed on
(T,S,K) rows/columns and broadcast; only the cross term needs the full (T,S,S,K) grid.
"""

from __future__ import annotations

import math
from typing import Tuple

import torch
from torch import Tensor

ALPHA_MIN = 1.0 / 255.0
T_MIN = 1e-4
LOG_T_MIN = math.log(T_MIN)


def _weights(xs: Tensor, ys: Tensor, means: Tensor, conics: Tensor, opac: Tensor, radii: Tensor, pad: Tensor,
             alpha_max: float):
    """Recomputable forward pieces.

    xs, ys: (T,S) pixel-centre columns / rows of each tile; means (T,K,2); conics (T,K,3);
    opac, radii, pad (T,K). Full-grid tensors are (T,S,S,K) laid out (tile, row, column, slot).
    """
    dx = (xs[:, :, None] - means[:, None, :, 0])[:, None]  # (T,1,S,K)
    dy = (ys[:, :, None] - means[:, None, :, 1])[:, :, None]  # (T,S,1,K)
    a, b, c = (conics[:, None, None, :, i] for i in range(3))
    r = radii[:, None, None, :]
    in_x = (dx.abs() <= r) & ~pad[:, None, None, :]
    in_y = dy.abs() <= r
    power = (0.5 * a * dx * dx + b * dx * dy) + 0.5 * c * dy * dy
    e = torch.exp(-power)
    raw = opac[:, None, None, :] * e
    keep = (raw >= ALPHA_MIN) & in_x & in_y
    alpha = torch.where(keep, raw.clamp_max(alpha_max), 0.0)
    log_t = torch.log1p(-alpha)
    cum = torch.cumsum(log_t, -1)
    t_before = torch.exp(cum - log_t)
    contrib = cum > LOG_T_MIN  # transmittance after slot k stays above 1e-4
    w = torch.where(contrib, alpha * t_before, 0.0)
    return dx, dy, e, raw, alpha, keep, contrib, t_before, w


class CompositeTiles(torch.autograd.Function):
    """(xs, ys, means, conics, opac, feats, radii, pad, alpha_max) -> out (T,S·S,F), acc (T,S·S)."""

    @staticmethod
    def forward(ctx, xs: Tensor, ys: Tensor, means: Tensor, conics: Tensor, opac: Tensor, feats: Tensor,
                radii: Tensor, pad: Tensor, alpha_max: float) -> Tuple[Tensor, Tensor]:
        w = _weights(xs, ys, means, conics, opac, radii, pad, alpha_max)[-1].flatten(1, 2)  # (T,P,K)
        out = torch.bmm(w, feats)
        acc = w.sum(-1)
        ctx.save_for_backward(xs, ys, means, conics, opac, feats, radii, pad)
        ctx.alpha_max = alpha_max
        return out, acc

    @staticmethod
    def backward(ctx, g_out: Tensor, g_acc: Tensor):
        xs, ys, means, conics, opac, feats, radii, pad = ctx.saved_tensors
        dx, dy, e, raw, alpha, keep, contrib, t_before, w = _weights(xs, ys, means, conics, opac, radii, pad,
                                                                     ctx.alpha_max)
        T, S, K = xs.shape[0], xs.shape[1], means.shape[1]
        wf = w.flatten(1, 2)
        g_feats = torch.bmm(wf.transpose(1, 2), g_out)  # (T,K,F)
        g_w = (torch.bmm(g_out, feats.transpose(1, 2)) + g_acc[..., None]).view(T, S, S, K)
        gw_w = g_w * w
        after = gw_w.sum(-1, keepdim=True) - torch.cumsum(gw_w, -1)  # Σ_{j>k} g_j w_j
        g_alpha = torch.where(contrib, g_w * t_before, 0.0) - after / (1 - alpha)
        # Through α = min(alpha_max, o e^{-power}) on kept, unclamped slots only.
        g_raw = torch.where(keep & (raw < ctx.alpha_max), g_alpha, 0.0)
        g_raw_e = g_raw * e
        g_opac = g_raw_e.sum((1, 2))
        g_pow = -g_raw_e * opac[:, None, None, :]  # dL/dpower, (T,S,S,K)
        # Separable reductions: Σ_p g dx² = Σ_x dx² Σ_y g, etc.; only Σ_p g dx dy needs the grid.
        gx = g_pow.sum(1)  # (T,S,K) over rows -> per column
        gy = g_pow.sum(2)  # (T,S,K) over columns -> per row
        dx1, dy1 = dx[:, 0], dy[:, :, 0]  # (T,S,K)
        s_dx, s_dy = (gx * dx1).sum(1), (gy * dy1).sum(1)  # Σ g dx, Σ g dy: (T,K)
        s_dxx, s_dyy = (gx * dx1 * dx1).sum(1), (gy * dy1 * dy1).sum(1)
        s_dxy = ((g_pow * dx).sum(2) * dy1).sum(1)
        a, b, c = conics.unbind(-1)
        g_means = torch.stack([-(a * s_dx + b * s_dy), -(b * s_dx + c * s_dy)], -1)
        g_conics = torch.stack([0.5 * s_dxx, s_dxy, 0.5 * s_dyy], -1)
        return None, None, g_means, g_conics, g_opac, g_feats, None, None, None


def composite_tiles(xs: Tensor, ys: Tensor, means: Tensor, conics: Tensor, opac: Tensor, feats: Tensor,
                    radii: Tensor, pad: Tensor, alpha_max: float = 0.99) -> Tuple[Tensor, Tensor]:
    """Composite a chunk of square tiles.

    Args:
        xs, ys: (T,S) pixel-centre x of each tile column / y of each tile row.
        means (T,K,2); conics (T,K,3); opac (T,K); feats (T,K,F); radii (T,K) support half-width in
        pixels; pad (T,K) bool, True on padded slots.
    Returns:
        out (T,S·S,F) and acc (T,S·S), pixels row-major inside the tile.
    """
    return CompositeTiles.apply(xs, ys, means, conics, opac, feats, radii, pad, alpha_max)
