"""Front-to-back alpha compositing of one chunk of tiles, with a hand-written backward.

Autograd through the (tiles × pixels × slots) tensors would keep ~10 of them alive per chunk until
the backward pass; this Function keeps only its (tiles × slots) inputs and recomputes the rest, so
memory stays bounded by one chunk.

Per pixel p and depth-ordered slot k (3DGS rules):
    power_k = ½ a dx² + ½ c dy² + b dx dy,  d = p - μ_k
    α_k = min(alpha_max, o_k exp(-power_k)); skipped (α_k = 0) if power_k < 0 or α_k < 1/255
    T_k = Π_{j<k} (1 - α_j);  slot k is composited only while T_k (1 - α_k) > 1e-4 (early stop)
    w_k = α_k T_k,  out = Σ_k w_k f_k,  acc = Σ_k w_k
"""

from __future__ import annotations

from typing import Tuple

import torch
from torch import Tensor

ALPHA_MIN = 1.0 / 255.0
T_MIN = 1e-4


def _weights(pix: Tensor, means: Tensor, conics: Tensor, opac: Tensor, radii: Tensor, pad: Tensor,
             alpha_max: float):
    """Recomputable forward pieces. pix (T,P,2); means (T,K,2); conics (T,K,3); opac, radii, pad (T,K)."""
    dx = pix[:, :, None, 0] - means[:, None, :, 0]  # (T,P,K)
    dy = pix[:, :, None, 1] - means[:, None, :, 1]
    r = radii[:, None, :]
    # The splat's support is its 3σ square: results then do not depend on the tiling.
    inside = (dx.abs() <= r) & (dy.abs() <= r) & ~pad[:, None, :]
    a, b, c = (conics[:, None, :, i] for i in range(3))
    power = 0.5 * (a * dx * dx + c * dy * dy) + b * dx * dy
    e = torch.exp(-power)
    raw = opac[:, None, :] * e
    alpha = raw.clamp_max(alpha_max)
    keep = (power >= 0) & (alpha >= ALPHA_MIN) & inside
    alpha = torch.where(keep, alpha, torch.zeros_like(alpha))
    log_t = torch.log1p(-alpha)
    cum = torch.cumsum(log_t, -1)
    contrib = cum > torch.log(torch.tensor(T_MIN, dtype=cum.dtype))  # T after slot k > 1e-4
    t_before = torch.exp(cum - log_t)
    w = torch.where(contrib, alpha * t_before, torch.zeros_like(alpha))
    return dx, dy, e, raw, alpha, keep, contrib, t_before, w


class CompositeTiles(torch.autograd.Function):
    """(pix, means, conics, opac, feats, radii, pad, alpha_max) -> out (T,P,F), acc (T,P)."""

    @staticmethod
    def forward(ctx, pix: Tensor, means: Tensor, conics: Tensor, opac: Tensor, feats: Tensor, radii: Tensor,
                pad: Tensor, alpha_max: float) -> Tuple[Tensor, Tensor]:
        w = _weights(pix, means, conics, opac, radii, pad, alpha_max)[-1]
        out = torch.bmm(w, feats)
        acc = w.sum(-1)
        ctx.save_for_backward(pix, means, conics, opac, feats, radii, pad)
        ctx.alpha_max = alpha_max
        return out, acc

    @staticmethod
    def backward(ctx, g_out: Tensor, g_acc: Tensor):
        pix, means, conics, opac, feats, radii, pad = ctx.saved_tensors
        dx, dy, e, raw, alpha, keep, contrib, t_before, w = _weights(pix, means, conics, opac, radii, pad,
                                                                     ctx.alpha_max)
        g_feats = torch.bmm(w.transpose(1, 2), g_out)  # (T,K,F)
        g_w = torch.bmm(g_out, feats.transpose(1, 2)) + g_acc[..., None]  # (T,P,K)
        gw_w = g_w * w
        after = gw_w.sum(-1, keepdim=True) - torch.cumsum(gw_w, -1)  # Σ_{j>k} g_j w_j
        g_alpha = torch.where(contrib, g_w * t_before, torch.zeros_like(g_w)) - after / (1 - alpha)
        # Through α = min(alpha_max, o e^{-power}) on kept, unclamped slots only.
        g_raw = torch.where(keep & (raw < ctx.alpha_max), g_alpha, torch.zeros_like(g_alpha))
        g_opac = (g_raw * e).sum(1)
        g_pow = -g_raw * raw  # dL/dpower
        a, b, c = (conics[:, None, :, i] for i in range(3))
        g_means = torch.stack([-(g_pow * (a * dx + b * dy)).sum(1), -(g_pow * (b * dx + c * dy)).sum(1)], -1)
        g_conics = torch.stack([(0.5 * g_pow * dx * dx).sum(1), (g_pow * dx * dy).sum(1),
                                (0.5 * g_pow * dy * dy).sum(1)], -1)
        return None, g_means, g_conics, g_opac, g_feats, None, None, None


def composite_tiles(pix: Tensor, means: Tensor, conics: Tensor, opac: Tensor, feats: Tensor, radii: Tensor,
                    pad: Tensor, alpha_max: float = 0.99) -> Tuple[Tensor, Tensor]:
    """Composite a chunk: pix (T,P,2); means (T,K,2); conics (T,K,3); opac (T,K); feats (T,K,F);
    radii (T,K) support half-width in pixels; pad (T,K) bool -> out (T,P,F), acc (T,P)."""
    return CompositeTiles.apply(pix, means, conics, opac, feats, radii, pad, alpha_max)
