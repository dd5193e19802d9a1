"""Gaussian head of the Triplane-Gaussian analogue (registry kind ``field``, key ``gaussian_mlp``).

Triplane-Gaussian's GS decoder: the triplane features at each point (3 planes concatenated) and
the input-image features projected onto it go through an MLP (2 hidden layers of 128, SiLU) and
one linear layer per attribute (``GSLayer``), initialised so that every Gaussian starts small,
faint and axis-aligned:

    offset   = (sigmoid(v) - 1/2) · 2 · max_offset      (TGS: ±half a 32² token cell; zero init)
    opacity  = sigmoid(v)                                (init 0.1; zero weights)
    scale    = min(exp(v), max_scale) · (1, 1, 1)        (TGS: trunc_exp, clip 0.2, init e^-5)
    rotation = v / |v| (wxyz)                            (init (1, 0, 0, 0); zero weights)
    colour   = sigmoid(v), RGB + the E embedding channels (ours: TGS predicts degree-3 SH
               coefficients; our splatter composites plain colour channels, so colour is view
               independent)

As a ``field`` it is called like the NeRF field, ``field(triplanes, points, heads=None,
point_features=None)``, so :class:`~moremouse.models.lifting.PixelAlignedField` (``lift:
pixel_aligned``) hands it the pixel features at each point's projection into the input image,
our analogue of TGS's projected image features.
"""

from __future__ import annotations

import math
from typing import Dict, Optional, Sequence

import torch
from torch import Tensor, nn

from ..errors import ConfigError
from ..registry import register
from .activations import trunc_exp
from .field import _mlp, sample_triplanes

GAUSSIAN_HEADS = ("offset", "opacity", "scale", "rotation", "features")


@register("field", "gaussian_mlp")
class GaussianHeadField(nn.Module):
    """Triplane features at points -> 3D Gaussian attributes (see the module doc).

    Args (Triplane-Gaussian's values in brackets, in its radius-0.6 frame):
        in_channels: triplane channels C [80]; filled from the decoder by MoReMouseNet.
        radius: half-size of the triplane cube; aggregate: ``concat`` [concat] | ``sum``.
        width [128], hidden_layers [2], activation [silu]: the shared MLP.
        embedding_channels: E extra colour channels (the geodesic embedding); 0 = RGB only.
        point_channels: per-point input features besides the triplane samples (pixel-aligned lift).
        max_offset: largest offset of a Gaussian from its point, per axis [0.01875].
        max_scale: scale clip [0.2]; init_log_scale [-5.0]; init_opacity [0.1].

    forward(triplanes (B,3,C,H,W), points (B,N,3), heads=None, point_features=None) ->
    {offset (B,N,3), opacity (B,N,1), scale (B,N,3), rotation (B,N,4) unit wxyz, features (B,N,3+E)}.
    """

    def __init__(self, in_channels: int, radius: float = 0.87, aggregate: str = "concat", width: int = 128,
                 hidden_layers: int = 2, activation: str = "silu", embedding_channels: int = 3,
                 point_channels: int = 0, max_offset: float = 0.0272, max_scale: float = 0.29,
                 init_log_scale: float = -5.0, init_opacity: float = 0.1):
        super().__init__()
        acts = {"silu": nn.SiLU, "relu": nn.ReLU}
        if activation not in acts:
            raise ConfigError(f"gaussian_mlp activation must be one of {sorted(acts)}, got {activation!r}")
        if aggregate not in ("concat", "sum"):
            raise ConfigError(f"triplane aggregate must be 'concat' or 'sum', got {aggregate!r}")
        if max_offset < 0 or max_scale <= 0 or not 0 < init_opacity < 1:
            raise ConfigError(f"gaussian_mlp needs max_offset >= 0, max_scale > 0 and 0 < init_opacity < 1, got "
                              f"{max_offset}, {max_scale}, {init_opacity}")
        self.radius, self.aggregate = float(radius), aggregate
        self.embedding_channels, self.point_channels = int(embedding_channels), int(point_channels)
        self.max_offset, self.max_scale = float(max_offset), float(max_scale)
        n_in = in_channels * (3 if aggregate == "concat" else 1) + self.point_channels
        self.trunk = _mlp(n_in, width, hidden_layers, None, acts[activation])
        d = width if hidden_layers > 0 else n_in
        outs = {"offset": 3, "opacity": 1, "scale": 3, "rotation": 4, "features": 3 + self.embedding_channels}
        self.heads = nn.ModuleDict({k: nn.Linear(d, n) for k, n in outs.items()})
        with torch.no_grad():
            for k in ("offset", "opacity", "scale", "rotation"):
                self.heads[k].weight.zero_()
            self.heads["offset"].bias.zero_()
            self.heads["opacity"].bias.fill_(math.log(init_opacity / (1 - init_opacity)))
            self.heads["scale"].bias.fill_(float(init_log_scale))
            self.heads["rotation"].bias.copy_(torch.tensor([1.0, 0.0, 0.0, 0.0]))

    def forward(self, triplanes: Tensor, points: Tensor, heads: Optional[Sequence[str]] = None,
                point_features: Optional[Tensor] = None) -> Dict[str, Tensor]:
        names = list(heads or GAUSSIAN_HEADS)
        unknown = [n for n in names if n not in GAUSSIAN_HEADS]
        if unknown:
            raise ValueError(f"gaussian_mlp has no {unknown} head(s); it has {list(GAUSSIAN_HEADS)} "
                             "(a NeRF / DMTet renderer needs the multihead_mlp field)")
        if self.point_channels and (point_features is None or point_features.shape[-1] != self.point_channels):
            raise ValueError(f"this field takes {self.point_channels} per-point feature channels (point_features), "
                             f"got {None if point_features is None else tuple(point_features.shape)}")
        x = sample_triplanes(triplanes, points.to(triplanes.dtype), self.radius, self.aggregate)
        if self.point_channels:
            x = torch.cat([x, point_features.to(x)], -1)
        h = self.trunk(x).float()
        out = {}
        for name in names:
            v = self.heads[name](h)
            if name == "offset":
                v = (torch.sigmoid(v) - 0.5) * (2 * self.max_offset)
            elif name == "opacity":
                v = torch.sigmoid(v)
            elif name == "scale":
                v = trunc_exp(v).clamp_max(self.max_scale)
            elif name == "rotation":
                v = v / v.norm(dim=-1, keepdim=True).clamp_min(1e-8)
            else:
                v = torch.sigmoid(v)
            out[name] = v
        return out


__all__ = ["GaussianHeadField", "GAUSSIAN_HEADS"]
