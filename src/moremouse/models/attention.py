"""Transformer building blocks shared by the image encoders and the triplane decoder.

All attention goes through :func:`torch.nn.functional.scaled_dot_product_attention`, which picks
a flash / memory-efficient kernel when one exists (the 3·64² = 12288 triplane tokens of the paper
configuration would need ~10 GB for an explicit attention matrix)."""

from __future__ import annotations

from typing import Optional

import torch.nn.functional as F
from torch import Tensor, nn


class Attention(nn.Module):
    """Multi-head attention with its own inner width (``heads * head_dim``).

    Self-attention when ``context`` is None; cross-attention to ``context`` (B, Lc, context_dim)
    otherwise. x: (B, L, dim) -> (B, L, dim).
    """

    def __init__(self, dim: int, heads: int, head_dim: int, context_dim: Optional[int] = None,
                 qkv_bias: bool = False):
        super().__init__()
        inner = heads * head_dim
        self.heads, self.head_dim = heads, head_dim
        self.to_q = nn.Linear(dim, inner, bias=qkv_bias)
        self.to_k = nn.Linear(context_dim or dim, inner, bias=qkv_bias)
        self.to_v = nn.Linear(context_dim or dim, inner, bias=qkv_bias)
        self.to_out = nn.Linear(inner, dim)

    def _split(self, x: Tensor) -> Tensor:
        b, l, _ = x.shape
        return x.view(b, l, self.heads, self.head_dim).transpose(1, 2)  # (B, heads, L, head_dim)

    def forward(self, x: Tensor, context: Optional[Tensor] = None) -> Tensor:
        ctx = x if context is None else context
        q, k, v = self._split(self.to_q(x)), self._split(self.to_k(ctx)), self._split(self.to_v(ctx))
        out = F.scaled_dot_product_attention(q, k, v)
        b, _, l, _ = out.shape
        return self.to_out(out.transpose(1, 2).reshape(b, l, self.heads * self.head_dim))


class FeedForward(nn.Sequential):
    """Two-layer GELU MLP: (…, dim) -> (…, dim)."""

    def __init__(self, dim: int, mlp_ratio: float = 4.0):
        hidden = int(dim * mlp_ratio)
        super().__init__(nn.Linear(dim, hidden), nn.GELU(), nn.Linear(hidden, dim))


class TransformerBlock(nn.Module):
    """Pre-norm block: self-attention, optional cross-attention to a context, MLP (all residual).

    x: (B, L, dim), context: (B, Lc, context_dim) or None -> (B, L, dim).
    """

    def __init__(self, dim: int, heads: int, head_dim: int, context_dim: Optional[int] = None,
                 mlp_ratio: float = 4.0, qkv_bias: bool = False):
        super().__init__()
        self.norm1 = nn.LayerNorm(dim)
        self.self_attn = Attention(dim, heads, head_dim, qkv_bias=qkv_bias)
        self.cross_attn = None
        if context_dim is not None:
            self.norm2 = nn.LayerNorm(dim)
            self.cross_attn = Attention(dim, heads, head_dim, context_dim=context_dim, qkv_bias=qkv_bias)
        self.norm3 = nn.LayerNorm(dim)
        self.mlp = FeedForward(dim, mlp_ratio)

    def forward(self, x: Tensor, context: Optional[Tensor] = None) -> Tensor:
        x = x + self.self_attn(self.norm1(x))
        if self.cross_attn is not None:
            if context is None:
                raise ValueError("this TransformerBlock has cross-attention and needs a context")
            x = x + self.cross_attn(self.norm2(x), context)
        return x + self.mlp(self.norm3(x))
