"""Triplane field (registry kind ``field``): 3D points -> density / colour+embedding / deformation.

Plane order and axes: plane 0 = xy, plane 1 = xz, plane 2 = yz. A point p inside the cube
[-radius, radius]³ is looked up with ``grid_sample`` at (p_a, p_b) / radius on each plane
(bilinear, align_corners=False, zero outside). The three samples are concatenated (default;
MLP input 3·C) or summed (input C).
"""

from __future__ import annotations

from typing import Dict, Optional, Sequence

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from ..registry import register

#: Which point coordinates index each plane (grid_sample x = width axis, y = height axis).
PLANE_AXES = ((0, 1), (0, 2), (1, 2))
HEADS = ("density", "features", "deformation", "sdf")


def sample_triplanes(triplanes: Tensor, points: Tensor, radius: float, aggregate: str = "concat") -> Tensor:
    """Bilinear triplane lookup.

    Args:
        triplanes: (B, 3, C, H, W).
        points: (B, N, 3) in the scene frame; the planes span [-radius, radius].
    Returns:
        (B, N, 3C) for ``concat`` or (B, N, C) for ``sum``.
    """
    b, three, c, h, w = triplanes.shape
    if three != 3 or points.shape[0] != b or points.shape[-1] != 3:
        raise ValueError(f"triplanes (B,3,C,H,W) {tuple(triplanes.shape)} and points (B,N,3) "
                         f"{tuple(points.shape)} do not match")
    uv = torch.stack([points[..., list(ax)] for ax in PLANE_AXES], 1) / radius  # (B, 3, N, 2)
    feats = F.grid_sample(triplanes.reshape(b * 3, c, h, w), uv.reshape(b * 3, 1, -1, 2).to(triplanes.dtype),
                          mode="bilinear", padding_mode="zeros", align_corners=False)  # (B*3, C, 1, N)
    feats = feats.view(b, 3, c, -1).permute(0, 3, 1, 2)  # (B, N, 3, C)
    if aggregate == "concat":
        return feats.reshape(b, -1, 3 * c)
    if aggregate == "sum":
        return feats.sum(2)
    raise ValueError(f"triplane aggregate must be 'concat' or 'sum', got {aggregate!r}")


def _mlp(n_in: int, width: int, n_hidden: int, n_out: Optional[int], act) -> nn.Sequential:
    layers, d = [], n_in
    for _ in range(n_hidden):
        layers += [nn.Linear(d, width), act()]
        d = width
    if n_out is not None:
        layers.append(nn.Linear(d, n_out))
    return nn.Sequential(*layers)


@register("field", "multihead_mlp")
class MultiHeadMLPField(nn.Module):
    """Shared trunk + heads over triplane features.

    Args (paper in brackets):
        in_channels: triplane channels C [80]; filled from the decoder when omitted.
        radius: half-size of the triplane cube [0.87].
        aggregate: ``concat`` | ``sum``.
        width: neurons [64]; trunk_layers: shared hidden layers [10]; head_layers: hidden layers per head [1].
        embedding_channels: E extra feature channels [3]; 0 = no embedding (RGB only).
        point_channels: per-point input features besides the triplane samples [0; non-paper:
            pixel-aligned image features, see :class:`moremouse.models.lifting.PixelAlignedField`].
        heads: which heads exist: ``density`` (1, raw: the renderer adds the bias and activation),
            ``features`` (3 + E, sigmoid), ``deformation`` (3, ``deformation_scale``·tanh, for DMTet),
            ``sdf`` (1, raw).

    forward(triplanes (B,3,C,H,W), points (B,N,3), heads=None) -> dict of (B, N, k) tensors named
    like the heads (``heads`` picks a subset, so NeRF rendering skips the deformation head).
    """

    def __init__(self, in_channels: int, radius: float = 0.87, aggregate: str = "concat", width: int = 64,
                 trunk_layers: int = 10, head_layers: int = 1, embedding_channels: int = 3,
                 heads: Sequence[str] = ("density", "features", "deformation"), deformation_scale: float = 1.0 / 64,
                 activation: str = "silu", point_channels: int = 0):
        super().__init__()
        unknown = set(heads) - set(HEADS)
        if unknown or "density" not in heads and "sdf" not in heads:
            raise ValueError(f"field heads must be drawn from {HEADS} and include density or sdf, got {list(heads)}")
        if aggregate not in ("concat", "sum"):
            raise ValueError(f"triplane aggregate must be 'concat' or 'sum', got {aggregate!r}")
        acts = {"silu": nn.SiLU, "relu": nn.ReLU}
        if activation not in acts:
            raise ValueError(f"field activation must be one of {sorted(acts)}, got {activation!r}")
        act = acts[activation]
        self.radius, self.aggregate, self.embedding_channels = float(radius), aggregate, int(embedding_channels)
        self.deformation_scale = float(deformation_scale)
        self.point_channels = int(point_channels)
        n_in = in_channels * (3 if aggregate == "concat" else 1) + self.point_channels
        self.trunk = _mlp(n_in, width, trunk_layers, None, act)
        d = width if trunk_layers > 0 else n_in
        outs = {"density": 1, "features": 3 + self.embedding_channels, "deformation": 3, "sdf": 1}
        self.heads = nn.ModuleDict({h: _mlp(d, width, head_layers, outs[h], act) for h in heads})

    def forward(self, triplanes: Tensor, points: Tensor, heads: Optional[Sequence[str]] = None,
                point_features: Optional[Tensor] = None) -> Dict[str, Tensor]:
        """``point_features`` (B, N, point_channels): extra per-point inputs (pixel-aligned image
        features), required when the field was built with ``point_channels > 0``."""
        x = sample_triplanes(triplanes, points, self.radius, self.aggregate)
        if self.point_channels:
            if point_features is None or point_features.shape[-1] != self.point_channels:
                raise ValueError(f"this field takes {self.point_channels} per-point feature channels "
                                 f"(point_features), got {None if point_features is None else tuple(point_features.shape)}")
            x = torch.cat([x, point_features.to(x)], -1)
        feats = self.trunk(x)
        out = {}
        for name in heads or list(self.heads):
            if name not in self.heads:
                raise ValueError(f"field has no {name!r} head; it has {list(self.heads)}")
            y = self.heads[name](feats)
            if name == "features":
                y = torch.sigmoid(y)
            elif name == "deformation":
                y = self.deformation_scale * torch.tanh(y)
            out[name] = y
        return out
