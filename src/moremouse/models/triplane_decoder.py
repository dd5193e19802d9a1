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


class TriplaneTokenDecoder(nn.Module):
    """Shared parts of the token-based triplane decoders: the learnable triplane tokens (1, 3·P², C),
    token n = (plane, row, column) row-major; the optional query bias; gradient-checkpointed
    blocks; the per-plane transposed-convolution upsampler to (B, 3, C_out, P·up, P·up)."""

    def _init_tokens(self, plane_size: int, channels: int, out_channels: int, upsample: int,
                     gradient_checkpointing: bool) -> None:
        self.plane_size, self.channels, self.out_channels, self.upsample = plane_size, channels, out_channels, upsample
        self.gradient_checkpointing = gradient_checkpointing
        self.tokens = nn.Parameter(torch.randn(1, 3 * plane_size * plane_size, channels) / channels ** 0.5)
        self.base_planes: Optional[nn.Parameter] = None

    def _init_base_planes(self, enabled: bool) -> None:
        """``enabled``: a learned input-independent triplane (1, 3, C_out, P·up, P·up) added to the
        upsampled planes (ours, not in the paper): the field can fit the average mouse from the
        first steps at full texel resolution, and the transformer learns the image-dependent rest."""
        if enabled:
            r = self.plane_size * self.upsample
            self.base_planes = nn.Parameter(0.1 * torch.randn(1, 3, self.out_channels, r, r))

    def _make_upsampler(self) -> nn.Module:
        return nn.ConvTranspose2d(self.channels, self.out_channels, kernel_size=self.upsample, stride=self.upsample)

    @property
    def resolution(self) -> int:
        return self.plane_size * self.upsample

    def query_tokens(self, batch: int, query_bias: Optional[Tensor] = None) -> Tensor:
        """The learned tokens expanded to (batch, 3·P², C), plus ``query_bias`` (batch, 3·P², C)."""
        x = self.tokens.expand(batch, -1, -1)
        if query_bias is not None:
            if query_bias.shape[1:] != self.tokens.shape[1:]:
                raise ValueError(f"query_bias must be (B, {self.tokens.shape[1]}, {self.channels}), "
                                 f"got {tuple(query_bias.shape)}")
            x = x + query_bias
        return x

    def run_blocks(self, blocks: nn.ModuleList, x: Tensor, context: Tensor) -> Tensor:
        """x (B, L, D), context (B, Lc, Dc) through ``blocks``, recomputed in backward when
        gradient checkpointing is on and training."""
        for blk in blocks:
            if self.gradient_checkpointing and self.training and torch.is_grad_enabled():
                x = checkpoint(blk, x, context, use_reentrant=False)
            else:
                x = blk(x, context)
        return x

    def upsample_planes(self, x: Tensor) -> Tensor:
        """tokens (B, 3·P², C) -> triplanes (B, 3, C_out, P·up, P·up) through ``self.upsampler``."""
        b, p, c = x.shape[0], self.plane_size, self.channels
        x = x.reshape(b, 3, p, p, c).permute(0, 1, 4, 2, 3).reshape(b * 3, c, p, p)
        x = self.upsampler(x).view(b, 3, self.out_channels, self.resolution, self.resolution)
        return x if self.base_planes is None else x + self.base_planes


@register("triplane_decoder", "transformer")
class TriplaneTransformer(TriplaneTokenDecoder):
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
                 mlp_ratio: float = 4.0, gradient_checkpointing: bool = False, base_planes: bool = False):
        super().__init__()
        if upsample < 1:
            raise ConfigError(f"triplane upsample factor must be >= 1, got {upsample}")
        self._init_tokens(plane_size, channels, out_channels, upsample, gradient_checkpointing)
        self._init_base_planes(base_planes)
        self.blocks = nn.ModuleList(
            TransformerBlock(channels, num_heads, head_dim, context_dim=cross_attention_dim, mlp_ratio=mlp_ratio)
            for _ in range(num_layers))
        self.norm = nn.LayerNorm(channels)
        self.upsampler = self._make_upsampler()

    def forward(self, context: Tensor, query_bias: Optional[Tensor] = None) -> Tensor:
        """``query_bias`` (B, 3·P², channels): added to the learned tokens (e.g. a projective lift)."""
        x = self.run_blocks(self.blocks, self.query_tokens(context.shape[0], query_bias), context)
        return self.upsample_planes(self.norm(x))
