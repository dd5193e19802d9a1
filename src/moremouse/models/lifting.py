"""Projective lifting of image patch features onto the triplane query tokens (not in the paper).

In the ``input_view`` frame the input camera has rotation I, so the model frame's x/y axes are the
image's u/v axes and every triplane token has a known place in the input image: the xy-plane
token at (x, y) sees the pixel of (x, y, 0); the xz-plane token at (x, z) the image column of
(x, 0, z); the yz-plane token at (y, z) the image row of (0, y, z) — all through the preprocessed
input camera (A·K, t), so the preprocessing zoom is undone exactly. Each token's query starts as
its learned token plus a projection of the patch features found there (bilinear lookup in the
patch grid; columns / rows are the patch grid averaged over v / u). The transformer still
cross-attends to every token; the lift only removes the need to learn where to look.

Why (measured, see README): the tiny LRM trained from random init on the CPU learned one mean
mouse and an input-independent triplane — its learned queries converged to a constant and its
cross-attention carried almost no image information. The paper's DINOv2-initialised, 12-layer
decoder trained on 8 GPUs does not need this; ``model=paper`` keeps ``lift: none``.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor, nn

#: the only lift there is besides ``none``
LIFTS = ("none", "project")


def plane_token_centres(plane_size: int, radius: float, device=None) -> Tensor:
    """(P,) centres of P cells spanning [-radius, radius] (grid_sample, align_corners=False)."""
    i = torch.arange(plane_size, dtype=torch.float32, device=device)
    return (2.0 * (i + 0.5) / plane_size - 1.0) * radius


def project_points(points: Tensor, K: Tensor, t: Tensor) -> Tensor:
    """Pixels of model-frame points seen by a camera with rotation I.

    Args:
        points: (B, N, 3); K: (B, 3, 3) pixel intrinsics; t: (B, 3) translation (X_cam = X + t).
    Returns:
        (B, N, 2) continuous pixel coordinates (u, v) (pixel i spans [i, i+1]).
    """
    X = points + t[:, None, :]
    z = X[..., 2:3].clamp_min(1e-4)
    uv1 = torch.einsum("bij,bnj->bni", K, torch.cat([X[..., :2] / z, torch.ones_like(z)], -1))
    return uv1[..., :2]


class ProjectiveLift(nn.Module):
    """Patch features -> additive query features (B, 3·P², channels) for the triplane decoder.

    Args:
        context_dim: width of the image tokens; channels: decoder width; plane_size: P;
        radius: half-size of the triplane cube (the field's radius).

    forward(tokens (B, L, C_img) with the last h·w tokens a row-major patch grid, grid (h, w),
    K (B,3,3) intrinsics of the preprocessed input image of size (H, W), t (B,3) its translation).
    """

    def __init__(self, context_dim: int, channels: int, plane_size: int, radius: float):
        super().__init__()
        self.plane_size, self.radius = int(plane_size), float(radius)
        self.norm = nn.LayerNorm(context_dim)
        self.proj = nn.ModuleList(nn.Linear(context_dim, channels) for _ in range(3))

    def forward(self, tokens: Tensor, grid: tuple, K: Tensor, t: Tensor, image_hw: tuple) -> Tensor:
        b, c = tokens.shape[0], tokens.shape[-1]
        h, w = grid
        if tokens.shape[1] < h * w:
            raise ValueError(f"lift: {tokens.shape[1]} image tokens cannot hold a {h}x{w} patch grid")
        feat = self.norm(tokens[:, -h * w:]).transpose(1, 2).reshape(b, c, h, w)
        K, t = K.to(feat).expand(b, 3, 3), t.to(feat).expand(b, 3)
        H, W = image_hw
        p = self.plane_size
        s = plane_token_centres(p, self.radius, feat.device)
        a, bb = torch.meshgrid(s, s, indexing="ij")  # rows, cols of a plane
        zero = torch.zeros_like(a)
        # plane 0 = xy (rows y, cols x); 1 = xz (rows z, cols x); 2 = yz (rows z, cols y)
        pts = torch.stack([torch.stack([bb, a, zero], -1), torch.stack([bb, zero, a], -1),
                           torch.stack([zero, bb, a], -1)], 0).reshape(1, 3 * p * p, 3).expand(b, -1, -1)
        uv = project_points(pts, K, t).view(b, 3, p * p, 2)
        g = torch.stack([uv[..., 0] / W * 2 - 1, uv[..., 1] / H * 2 - 1], -1)  # grid_sample coords
        xy = _lookup(feat, g[:, 0])
        cols = _lookup(feat.mean(2, keepdim=True), torch.stack([g[:, 1, :, 0], torch.zeros_like(g[:, 1, :, 0])], -1))
        rows = _lookup(feat.mean(3, keepdim=True), torch.stack([torch.zeros_like(g[:, 2, :, 1]), g[:, 2, :, 1]], -1))
        return torch.cat([proj(x) for proj, x in zip(self.proj, (xy, cols, rows))], 1)


def _lookup(feat: Tensor, g: Tensor) -> Tensor:
    """feat (B,C,h,w), g (B,N,2) in [-1,1] -> (B,N,C) (bilinear, border padding)."""
    out = F.grid_sample(feat, g[:, None], mode="bilinear", padding_mode="border", align_corners=False)
    return out[:, :, 0].transpose(1, 2)


__all__ = ["ProjectiveLift", "LIFTS", "project_points", "plane_token_centres"]
