"""Image tokens -> triplanes (registry kind ``triplane_decoder``).

Learnable triplane tokens (3·P² of width C) go through N transformer blocks (self-attention over
all triplane tokens, cross-attention to the image tokens, MLP); each plane is then upsampled by a
transposed convolution (kernel = stride = ``upsample``) to (B, 3, C_out, P·up, P·up).
"""

from __future__ import annotations

from typing import Optional

import torch
from torch import Tensor, nn
from torch.utils.checkpoint import checkpoint

from ..errors import ConfigError
from ..registry import register
from .attention import TransformerBlock


@register("triplane_decoder", "transformer")
class TriplaneTransformer(nn.Module):
    """Args (paper values in brackets):
        cross_attention_dim: image token width C_img [768]; filled from the encoder by
            :class:`~moremouse.models.reconstructor.MoReMouseNet` when omitted.
        plane_size: P [64]; channels: C [512]; num_layers [12]; num_heads [16]; head_dim [64].
        out_channels: C_out after the upsampler [80]; upsample: factor [2] (1 = 1×1 conv).
        gradient_checkpointing: recompute each block in backward (needed at paper scale).

    forward(tokens (B, L, cross_attention_dim)) -> triplanes (B, 3, C_out, P·up, P·up).
    """

    def __init__(self, cross_attention_dim: int, plane_size: int = 64, channels: int = 512, num_layers: int = 12,
                 num_heads: int = 16, head_dim: int = 64, out_channels: int = 80, upsample: int = 2,
                 mlp_ratio: float = 4.0, gradient_checkpointing: bool = False):
        super().__init__()
        if upsample < 1:
            raise ConfigError(f"triplane upsample factor must be >= 1, got {upsample}")
        self.plane_size, self.channels, self.out_channels, self.upsample = plane_size, channels, out_channels, upsample
        self.gradient_checkpointing = gradient_checkpointing
        self.tokens = nn.Parameter(torch.randn(1, 3 * plane_size * plane_size, channels) / channels ** 0.5)
        self.blocks = nn.ModuleList(
            TransformerBlock(channels, num_heads, head_dim, context_dim=cross_attention_dim, mlp_ratio=mlp_ratio)
            for _ in range(num_layers))
        self.norm = nn.LayerNorm(channels)
        self.upsampler = nn.ConvTranspose2d(channels, out_channels, kernel_size=upsample, stride=upsample)

    @property
    def resolution(self) -> int:
        return self.plane_size * self.upsample

    def forward(self, context: Tensor, query_bias: Optional[Tensor] = None) -> Tensor:
        """``query_bias`` (B, 3·P², channels): added to the learned tokens (e.g. a projective lift)."""
        b = context.shape[0]
        x = self.tokens.expand(b, -1, -1)
        if query_bias is not None:
            if query_bias.shape[1:] != self.tokens.shape[1:]:
                raise ValueError(f"query_bias must be (B, {self.tokens.shape[1]}, {self.channels}), "
                                 f"got {tuple(query_bias.shape)}")
            x = x + query_bias
        for blk in self.blocks:
            if self.gradient_checkpointing and self.training and torch.is_grad_enabled():
                x = checkpoint(blk, x, context, use_reentrant=False)
            else:
                x = blk(x, context)
        p, c = self.plane_size, self.channels
        x = self.norm(x).view(b, 3, p, p, c).permute(0, 1, 4, 2, 3).reshape(b * 3, c, p, p)
        x = self.upsampler(x)
        return x.view(b, 3, self.out_channels, self.resolution, self.resolution)
