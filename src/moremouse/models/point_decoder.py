"""Point decoder of the Triplane-Gaussian analogue: image tokens (+ triplanes) -> a point cloud.

Triplane-Gaussian (Zou et al., CVPR 2024) decodes a coarse point cloud from learnable point
tokens (2048 × 512) with a 10-layer transformer that cross-attends to the DINOv2 image tokens, a
zero-initialised linear layer giving xyz, then upsamples it ×2 and ×4 with Snowflake point
deconvolution (SPD) blocks to 16384 points, supervised with a Chamfer loss against ground-truth
point clouds. Ours (:class:`PointDecoder`):

* The coarse stage is the same shape of network (learnable point tokens, pre-norm transformer
  blocks with cross-attention to the encoder's tokens, zero-initialised linear output), but the
  output is a per-image *displacement* of a learned base point set, kept inside the cube by a
  tanh: p = extent · tanh(u_base + Δu(image)). The base set starts uniform in a ball of
  ``init_radius`` (deterministic, seeded). Ours: no Chamfer supervision exists in this framework
  (the losses compare renders), so zero-initialised points at the origin (TGS, which has the
  Chamfer term) would start as one blob; a learned base set gives the splats a spread start.
* Upsampling (:class:`PointSplit`, ours, in place of SPD): each parent point reads the triplane at
  its position (:func:`moremouse.models.field.sample_triplanes`), a small MLP plus one learned code
  per child gives each of ``factor`` children a bounded offset ``step · tanh(·)``; the step halves
  at every stage. SPD instead uses point transformers over parent features and image tokens.

Shapes: tokens (B, L, context_dim), triplanes (B, 3, C, H, W) -> points (B, N, 3) in the model
frame, N = num_points · Π upsample.
"""

from __future__ import annotations

import math
from typing import Optional, Sequence

import torch
from torch import Tensor, nn

from ..errors import ConfigError
from .attention import TransformerBlock
from .field import sample_triplanes


def ball_points(n: int, radius: float, seed: int = 0) -> Tensor:
    """(n, 3) points uniform in the ball of ``radius`` (seeded: the same set at every build)."""
    g = torch.Generator().manual_seed(int(seed))
    d = torch.randn(n, 3, generator=g)
    d = d / d.norm(dim=-1, keepdim=True).clamp_min(1e-8)
    r = torch.rand(n, 1, generator=g) ** (1.0 / 3.0)
    return d * r * radius


class PointSplit(nn.Module):
    """One upsampling stage: parents (B, M, 3) -> children (B, M·factor, 3), children of a parent
    contiguous. Offsets = step · tanh(MLP(triplane features at the parent, child code))."""

    def __init__(self, triplane_channels: int, width: int, factor: int, step: float, radius: float):
        super().__init__()
        if factor < 1 or step <= 0:
            raise ConfigError(f"point upsampling needs factor >= 1 and step > 0, got {factor}, {step}")
        self.factor, self.step, self.radius = int(factor), float(step), float(radius)
        self.inp = nn.Linear(3 * triplane_channels + 3, width)
        self.codes = nn.Parameter(torch.randn(self.factor, width) / math.sqrt(width))
        self.out = nn.Sequential(nn.SiLU(), nn.Linear(width, width), nn.SiLU(), nn.Linear(width, 3))

    def forward(self, points: Tensor, triplanes: Tensor) -> Tensor:
        b, m, _ = points.shape
        feats = sample_triplanes(triplanes, points.to(triplanes.dtype), self.radius).to(points.dtype)
        h = self.inp(torch.cat([feats, points / self.radius], -1))  # (B, M, W)
        h = h.unsqueeze(2) + self.codes.to(h)  # (B, M, f, W)
        offsets = self.step * torch.tanh(self.out(h))
        return (points.unsqueeze(2) + offsets).reshape(b, m * self.factor, 3)


class PointDecoder(nn.Module):
    """Image tokens -> coarse points -> upsampled points (see the module doc).

    Args (Triplane-Gaussian's values in brackets):
        context_dim: image-token width (filled from the encoder by MoReMouseNet) [768].
        triplane_channels: C of the triplanes the upsampler reads (filled from the decoder) [80].
        radius: half-size of the triplane cube.
        num_points: coarse points = learnable point tokens [2048]; width: token width [512];
        num_layers [10], num_heads [8], head_dim [64]: the point transformer.
        upsample: factors of the upsampling stages [[2, 4]] -> N = num_points · Π factors [16384].
        up_width: hidden width of each upsampling MLP (ours); up_step: largest child offset of the
            first stage, halved at each further stage (ours).
        extent: the points stay inside (-extent, extent)³ (default ``radius``; ours).
        init_radius: the base point set starts uniform in this ball (ours); seed: its draw.
    """

    def __init__(self, context_dim: int, triplane_channels: int, radius: float = 0.87, num_points: int = 2048,
                 width: int = 512, num_layers: int = 10, num_heads: int = 8, head_dim: int = 64,
                 upsample: Sequence[int] = (2, 4), up_width: int = 128, up_step: float = 0.06,
                 extent: Optional[float] = None, init_radius: float = 0.4, seed: int = 0, mlp_ratio: float = 4.0):
        super().__init__()
        if num_points < 1 or num_layers < 0:
            raise ConfigError(f"point decoder needs num_points >= 1 and num_layers >= 0, got {num_points}, {num_layers}")
        self.radius = float(radius)
        self.extent = float(extent if extent is not None else radius)
        if not 0 < init_radius < self.extent:
            raise ConfigError(f"point decoder init_radius must be in (0, extent={self.extent}), got {init_radius}")
        self.factors = [int(f) for f in upsample]
        self.num_points = int(num_points) * int(math.prod(self.factors))
        self.tokens = nn.Parameter(torch.randn(1, int(num_points), width) / math.sqrt(width))
        base = ball_points(int(num_points), float(init_radius), seed) / self.extent
        self.base = nn.Parameter(torch.atanh(base))  # (N0, 3) pre-tanh base positions
        self.blocks = nn.ModuleList(TransformerBlock(width, num_heads, head_dim, context_dim=context_dim,
                                                     mlp_ratio=mlp_ratio) for _ in range(num_layers))
        self.norm = nn.LayerNorm(width)
        self.out = nn.Linear(width, 3)
        nn.init.zeros_(self.out.weight)  # zero-initialised output layer (as TGS's PointOutLayer)
        nn.init.zeros_(self.out.bias)
        self.uppers = nn.ModuleList(PointSplit(triplane_channels, up_width, f, up_step / 2 ** i, self.radius)
                                    for i, f in enumerate(self.factors))

    def coarse(self, tokens: Tensor) -> Tensor:
        """tokens (B, L, context_dim) -> coarse points (B, num_points_coarse, 3)."""
        x = self.tokens.expand(tokens.shape[0], -1, -1).to(tokens.dtype)
        for blk in self.blocks:
            x = blk(x, tokens)
        delta = self.out(self.norm(x)).float()
        return self.extent * torch.tanh(self.base.unsqueeze(0) + delta)

    def forward(self, tokens: Tensor, triplanes: Tensor) -> Tensor:
        """tokens (B, L, context_dim), triplanes (B, 3, C, H, W) -> points (B, N, 3) (float32)."""
        points = self.coarse(tokens)
        for up in self.uppers:
            points = up(points, triplanes)
        return points


__all__ = ["PointDecoder", "PointSplit", "ball_points"]
