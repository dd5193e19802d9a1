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

from ..errors import ConfigError
from ..registry import register

#: Which point coordinates index each plane (grid_sample x = width axis, y = height axis).
PLANE_AXES = ((0, 1), (0, 2), (1, 2))
PLANE_INDEX = [i for ax in PLANE_AXES for i in ax]
HEADS = ("density", "features", "deformation", "sdf")
#: Points per block when the field runs without autograd on the CPU. A block's activations (block × width
#: floats) stay in the CPU cache and the activations run in place: about 3× faster on a 9×64 MLP
#: than one pass over a million points, with identical outputs (the MLP is per point).
NO_GRAD_BLOCK = 8192
#: Points per block (all batch elements together) when the field runs with autograd on the CPU
#: (the NeRF renderer already queries it in blocks this size; this covers other callers such as
#: the DMTet stage): each block's activations and, in backward, their gradients stay cache-sized,
#: where one pass over a large call spends most of its time on memory traffic and on page faults
#: of its large buffers. The same outputs, and gradients up to float rounding (the MLP is per
#: point; only the sums of the weight gradients over the points are split)
GRAD_BLOCK = 8192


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
    uv = (points[..., PLANE_INDEX] / radius).view(b, -1, 3, 2).transpose(1, 2)  # (B, 3, N, 2)
    feats = F.grid_sample(triplanes.reshape(b * 3, c, h, w), uv.reshape(b * 3, 1, -1, 2).to(triplanes.dtype),
                          mode="bilinear", padding_mode="zeros", align_corners=False)  # (B*3, C, 1, N)
    feats = feats.view(b, 3, c, -1).permute(0, 3, 1, 2)  # (B, N, 3, C)
    if aggregate == "concat":
        return feats.reshape(b, -1, 3 * c)
    if aggregate == "sum":
        return feats.sum(2)
    raise ConfigError(f"triplane aggregate must be 'concat' or 'sum', got {aggregate!r}")


def _run(seq: nn.Sequential, x: Tensor, inplace: bool) -> Tensor:
    """Apply ``seq`` to x (N, d); activations in place when ``inplace`` (only without autograd:
    each one follows a Linear, so it never overwrites the caller's tensor)."""
    for m in seq:
        if inplace and isinstance(m, nn.SiLU):
            x = F.silu(x, inplace=True)
        elif inplace and isinstance(m, nn.ReLU):
            x = F.relu(x, inplace=True)
        else:
            x = m(x)
    return x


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
        color_channels: 0 [paper: one trunk for every head]; k > 0 (ours): the last k triplane
            channels feed a trunk of their own (same depth and width) under the ``features`` head,
            the other channels the shared trunk of the geometry heads, so colour and embedding do
            not compete with density for the trunk's units and the planes' channels.

    forward(triplanes (B,3,C,H,W), points (B,N,3), heads=None) -> dict of (B, N, k) tensors named
    like the heads (``heads`` picks a subset, so NeRF rendering skips the deformation head).
    """

    def __init__(self, in_channels: int, radius: float = 0.87, aggregate: str = "concat", width: int = 64,
                 trunk_layers: int = 10, head_layers: int = 1, embedding_channels: int = 3,
                 heads: Sequence[str] = ("density", "features", "deformation"), deformation_scale: float = 1.0 / 64,
                 activation: str = "silu", point_channels: int = 0, color_channels: int = 0):
        super().__init__()
        if not 0 <= int(color_channels) < int(in_channels):
            raise ConfigError(f"field color_channels must be in [0, in_channels={in_channels}), got {color_channels}")
        unknown = set(heads) - set(HEADS)
        if unknown or "density" not in heads and "sdf" not in heads:
            raise ConfigError(f"field heads must be drawn from {HEADS} and include density or sdf, got {list(heads)}")
        if aggregate not in ("concat", "sum"):
            raise ConfigError(f"triplane aggregate must be 'concat' or 'sum', got {aggregate!r}")
        acts = {"silu": nn.SiLU, "relu": nn.ReLU}
        if activation not in acts:
            raise ConfigError(f"field activation must be one of {sorted(acts)}, got {activation!r}")
        act = acts[activation]
        self.radius, self.aggregate, self.embedding_channels = float(radius), aggregate, int(embedding_channels)
        self.deformation_scale = float(deformation_scale)
        self.point_channels = int(point_channels)
        self.color_channels = int(color_channels)
        planes = 3 if aggregate == "concat" else 1
        n_in = (in_channels - self.color_channels) * planes + self.point_channels
        self.trunk = _mlp(n_in, width, trunk_layers, None, act)
        n_color = self.color_channels * planes + self.point_channels
        self.color_trunk = _mlp(n_color, width, trunk_layers, None, act) if self.color_channels else None
        d = width if trunk_layers > 0 else n_in  # width of a trunk's output (its input without layers)
        d_color = width if trunk_layers > 0 or not self.color_channels else n_color
        outs = {"density": 1, "features": 3 + self.embedding_channels, "deformation": 3, "sdf": 1}
        self.heads = nn.ModuleDict({h: _mlp(d_color if h == "features" else d, width, head_layers, outs[h], act)
                                    for h in heads})

    def forward(self, triplanes: Tensor, points: Tensor, heads: Optional[Sequence[str]] = None,
                point_features: Optional[Tensor] = None) -> Dict[str, Tensor]:
        """``point_features`` (B, N, point_channels): extra per-point inputs (pixel-aligned image
        features), required when the field was built with ``point_channels > 0``.

        Without autograd the activations run in place and, on the CPU, the points in blocks of
        :data:`NO_GRAD_BLOCK` (same outputs, faster); with autograd on the CPU, in blocks of
        :data:`GRAD_BLOCK` points."""
        names = list(heads or list(self.heads))
        for name in names:
            if name not in self.heads:
                raise ValueError(f"field has no {name!r} head; it has {list(self.heads)}")
        if self.point_channels and (point_features is None or point_features.shape[-1] != self.point_channels):
            raise ValueError(f"this field takes {self.point_channels} per-point feature channels "
                             f"(point_features), got {None if point_features is None else tuple(point_features.shape)}")
        n = points.shape[1] if points.dim() == 3 else 0
        grad = torch.is_grad_enabled()
        block = max(1, GRAD_BLOCK // points.shape[0]) if grad and n else NO_GRAD_BLOCK
        if n <= block or points.device.type != "cpu":
            return self._forward(triplanes, points, names, point_features, not grad)
        parts = [self._forward(triplanes, points[:, i:i + block], names,
                               None if point_features is None else point_features[:, i:i + block], not grad)
                 for i in range(0, n, block)]
        return {k: torch.cat([p[k] for p in parts], 1) for k in names}

    def _trunk(self, trunk: nn.Sequential, triplanes: Tensor, points: Tensor, point_features: Optional[Tensor],
               inplace: bool) -> Tensor:
        """Triplane samples of ``points`` (+ their point features) through ``trunk``: (B, n, width)."""
        x = sample_triplanes(triplanes, points, self.radius, self.aggregate)
        if self.point_channels:
            x = torch.cat([x, point_features.to(x)], -1)
        return _run(trunk, x, inplace)

    def _forward(self, triplanes: Tensor, points: Tensor, names: Sequence[str], point_features: Optional[Tensor],
                 inplace: bool) -> Dict[str, Tensor]:
        """points (B, n, 3) -> {head: (B, n, k)}; ``inplace`` only without autograd."""
        if self.color_trunk is None:
            feats = color = self._trunk(self.trunk, triplanes, points, point_features, inplace)
        else:  # geometry heads: the first channels; features: the last color_channels, each through its trunk
            k = triplanes.shape[2] - self.color_channels
            feats = color = None
            if any(n != "features" for n in names):
                feats = self._trunk(self.trunk, triplanes[:, :, :k], points, point_features, inplace)
            if "features" in names:
                color = self._trunk(self.color_trunk, triplanes[:, :, k:], points, point_features, inplace)
        out = {}
        for name in names:
            y = _run(self.heads[name], color if name == "features" else feats, inplace)
            if name == "features":
                y = torch.sigmoid_(y) if inplace else torch.sigmoid(y)
            elif name == "deformation":
                y = self.deformation_scale * torch.tanh(y)
            out[name] = y
        return out
