"""StyleUNet: a U-Net whose decoder uses StyleGAN2 modulated convolutions (StyleAvatar, Wang et al. 2023),
the network AGAM uses to map the posed position map to Gaussian attribute maps. Pure torch.

Encoder: a 3×3 convolution, then ``depth`` stride-2 3×3 convolutions (LeakyReLU 0.2), keeping every
level as a skip. Decoder: per level bilinear ×2 upsampling, concatenation with the skip and two
modulated 3×3 convolutions with weight demodulation (StyleGAN2: w'_oik = s_i · w_oik, then
w''_oik = w'_oik / sqrt(Σ_ik w'_oik² + ε)); a final modulated 1×1 convolution without demodulation
("toRGB") gives the output channels and starts near zero (weights drawn with std 0.01, ours), so the
maps start close to the model's initial values while gradients already reach every layer. The style vector comes from a learned constant latent or a
pose code (a linear map of the flattened local pose) through a small mapping MLP.

Channel widths, depth and style size are ours (the paper does not give them).
"""

from __future__ import annotations

import math
from typing import List, Optional

import torch
import torch.nn.functional as F
from torch import Tensor, nn


class ModulatedConv2d(nn.Module):
    """k×k convolution whose weights are scaled per input channel by an affine map of the style.

    Args:
        in_channels, out_channels, kernel_size, style_dim: sizes.
        demodulate: StyleGAN2 weight demodulation (unit expected output variance).
    """

    def __init__(self, in_channels: int, out_channels: int, kernel_size: int, style_dim: int,
                 demodulate: bool = True) -> None:
        super().__init__()
        self.in_channels, self.out_channels, self.kernel_size = in_channels, out_channels, kernel_size
        self.demodulate = demodulate
        self.weight = nn.Parameter(torch.randn(out_channels, in_channels, kernel_size, kernel_size))
        self.scale = 1.0 / math.sqrt(in_channels * kernel_size * kernel_size)
        self.affine = nn.Linear(style_dim, in_channels)
        nn.init.normal_(self.affine.weight, std=0.1 / math.sqrt(style_dim))  # ours: styles start near 1
        nn.init.ones_(self.affine.bias)
        self.bias = nn.Parameter(torch.zeros(out_channels))

    def forward(self, x: Tensor, style: Tensor) -> Tensor:
        """x (B,Cin,H,W), style (B,S) -> (B,Cout,H,W)."""
        B, C, H, W = x.shape
        s = self.affine(style)  # (B,Cin)
        w = self.scale * self.weight[None] * s[:, None, :, None, None]  # (B,Cout,Cin,k,k)
        if self.demodulate:
            w = w * torch.rsqrt(w.pow(2).sum(dim=(2, 3, 4), keepdim=True) + 1e-8)
        out = F.conv2d(x.reshape(1, B * C, H, W), w.reshape(B * self.out_channels, C, self.kernel_size,
                                                            self.kernel_size),
                       padding=self.kernel_size // 2, groups=B)
        return out.reshape(B, self.out_channels, H, W) + self.bias[None, :, None, None]


class StyleUNet(nn.Module):
    """Encoder–decoder with skips and modulated decoder convolutions.

    Args:
        in_channels, out_channels: map channels in / out.
        base_channels: channels at full resolution (doubled per level, capped at ``max_channels``).
        depth: number of stride-2 levels (the input size must be divisible by 2**depth).
        style_dim: style vector size.
        pose_dim: size of the pose code input (0: the style comes from a learned constant latent).
    """

    def __init__(self, in_channels: int, out_channels: int, base_channels: int = 16, depth: int = 3,
                 style_dim: int = 32, max_channels: int = 256, pose_dim: int = 0) -> None:
        super().__init__()
        if depth < 1 or base_channels < 1:
            raise ValueError(f"StyleUNet needs depth >= 1 and base_channels >= 1, got {depth}, {base_channels}")
        self.depth, self.pose_dim = int(depth), int(pose_dim)
        ch = [min(base_channels * 2 ** i, max_channels) for i in range(depth + 1)]
        self.conv_in = nn.Conv2d(in_channels, ch[0], 3, padding=1)
        self.down = nn.ModuleList(nn.Conv2d(ch[i], ch[i + 1], 3, stride=2, padding=1) for i in range(depth))
        self.up1 = nn.ModuleList(ModulatedConv2d(ch[i + 1] + ch[i], ch[i], 3, style_dim) for i in range(depth))
        self.up2 = nn.ModuleList(ModulatedConv2d(ch[i], ch[i], 3, style_dim) for i in range(depth))
        self.to_out = ModulatedConv2d(ch[0], out_channels, 1, style_dim, demodulate=False)
        nn.init.normal_(self.to_out.weight, std=0.01)
        self.latent = nn.Parameter(torch.randn(1, style_dim))
        self.pose_in = nn.Linear(pose_dim, style_dim) if pose_dim > 0 else None
        self.mapping = nn.Sequential(nn.Linear(style_dim, style_dim), nn.LeakyReLU(0.2),
                                     nn.Linear(style_dim, style_dim))

    def style(self, batch: int, pose_code: Optional[Tensor] = None) -> Tensor:
        """(B,S) style vector: mapping(latent [+ linear(pose_code)])."""
        z = self.latent.expand(batch, -1)
        if self.pose_in is not None:
            if pose_code is None or pose_code.shape != (batch, self.pose_dim):
                raise ValueError(f"this StyleUNet needs a pose code (B={batch}, {self.pose_dim})")
            z = z + self.pose_in(pose_code)
        return self.mapping(z)

    def forward(self, x: Tensor, pose_code: Optional[Tensor] = None) -> Tensor:
        """x (B,Cin,U,U) -> (B,Cout,U,U); pose_code (B,pose_dim) when built with pose_dim > 0."""
        B, _, H, W = x.shape
        if H % (2 ** self.depth) or W % (2 ** self.depth):
            raise ValueError(f"StyleUNet of depth {self.depth} needs sizes divisible by {2 ** self.depth}, got {H}x{W}")
        s = self.style(B, pose_code)
        act = lambda t: F.leaky_relu(t, 0.2)  # noqa: E731
        h = act(self.conv_in(x))
        skips: List[Tensor] = [h]
        for conv in self.down:
            h = act(conv(h))
            skips.append(h)
        for i in reversed(range(self.depth)):
            h = F.interpolate(h, scale_factor=2.0, mode="bilinear", align_corners=False)
            h = act(self.up1[i](torch.cat([h, skips[i]], 1), s))
            h = act(self.up2[i](h, s))
        return self.to_out(h, s)


__all__ = ["ModulatedConv2d", "StyleUNet"]
