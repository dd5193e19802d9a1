"""TripoSR's image tokenizer and triplane backbone as registry components (``model=triposr``).

TripoSR (Tochilkin et al. 2024, github.com/VAST-AI-Research/TripoSR) is an LRM: a DINO ViT-B/16
reads the 512² image, a 1D transformer turns 3×32×32 learnable triplane tokens of 1024 channels
into triplane features by self-attention and cross-attention to the image tokens, a transposed
convolution upsamples them to 3×40×64×64, and a NeRF MLP decodes the triplane samples. The
existing ``multihead_mlp`` field expresses the NeRF MLP; this module adds what the project's
components cannot express:

* encoder ``dino_vit``: a Hugging Face ``ViTModel`` (TripoSR builds ``facebook/dino-vitb16``'s
  architecture and takes the weights from its own checkpoint), position embeddings interpolated
  to the input size, output = the last hidden state (CLS + patch tokens, final LayerNorm applied);
* triplane decoder ``triposr``: TripoSR's ``Transformer1D`` (GroupNorm over the token sequence,
  a linear projection in, pre-norm blocks with a GEGLU feed-forward, a linear projection out, a
  residual around the whole stack, no final LayerNorm) followed by its upsampler.

The official checkpoint's key names map onto these modules in :mod:`.triposr_weights`.
The renderer differences (box bounds, normalised step, axis convention) are in
:mod:`.triposr_renderer`.
"""

from __future__ import annotations

import functools
import math
import os
from typing import Any, Callable, Dict, Optional

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from ..errors import ConfigError
from ..registry import register
from .attention import TransformerBlock
from .encoders import HFImageEncoder
from .triplane_decoder import TriplaneTokenDecoder

#: ``facebook/dino-vitb16``'s config.json (the architecture TripoSR's image tokenizer builds);
#: used for random-init builds (``pretrained: null``).
DINO_VITB16 = dict(hidden_size=768, num_hidden_layers=12, num_attention_heads=12, intermediate_size=3072,
                   patch_size=16, image_size=224, layer_norm_eps=1e-12, hidden_act="gelu", qkv_bias=True,
                   hidden_dropout_prob=0.0, attention_probs_dropout_prob=0.0)


@register("encoder", "dino_vit")
class DinoViTEncoder(HFImageEncoder):
    """DINO ViT (transformers ``ViTModel``, no pooler); tokens = CLS + patch tokens of the last layer.

    Args:
        pretrained: local snapshot folder or hub id of a ViT checkpoint (e.g.
            ``facebook/dino-vitb16``); ``None`` builds the dino-vitb16 architecture (updated by
            ``config``) with random weights (TripoSR's case: its checkpoint holds the ViT weights,
            see ``model.pretrained_triposr``).
        image_size: input resolution [TripoSR 512 -> 32×32 patches + CLS = 1025 tokens of 768];
            the 14×14 position embeddings of the 224² config are interpolated to it.
        freeze: keep the weights fixed. local_files_only: never download.
        config: ``ViTConfig`` overrides for random init (smaller models in tests).
        gradient_checkpointing: recompute each ViT layer in backward.
        pos_interpolation: ``legacy`` [TripoSR]: the position-embedding interpolation of
            transformers 4.35, which TripoSR pins (bicubic with scale factor (S/patch + 0.1) / 14,
            see :func:`legacy_pos_interpolation`); ``transformers``: the installed library's (bicubic
            to the target size; a slightly different resampling when S/patch is not a multiple of 14).

    forward(images (B,H,W,3) or (B,3,H,W) in [0,1]) -> (B, 1 + (S/patch)², hidden_size).
    """

    #: the position embeddings are interpolated to the input size
    model_kwargs = {"interpolate_pos_encoding": True}

    def __init__(self, pretrained: Optional[str] = None, image_size: int = 512, freeze: bool = False,
                 local_files_only: bool = True, config: Optional[Dict[str, Any]] = None,
                 gradient_checkpointing: bool = False, pos_interpolation: str = "legacy"):
        super().__init__(image_size)
        if pos_interpolation not in ("legacy", "transformers"):
            raise ConfigError(f"dino_vit: pos_interpolation must be 'legacy' or 'transformers', got {pos_interpolation!r}")
        from transformers import ViTConfig, ViTModel

        if pretrained is None:
            cfg = ViTConfig(**{**DINO_VITB16, **(config or {})})
            self.model = ViTModel(cfg, add_pooling_layer=False)
        else:
            self.model = _load_vit(ViTModel, str(pretrained), local_files_only)
        patch = int(self.model.config.patch_size)
        if int(image_size) % patch:
            raise ConfigError(f"dino_vit: image_size {image_size} must be a multiple of the patch size {patch}")
        if gradient_checkpointing:  # transformers 5 renamed the method
            enable = getattr(self.model, "activation_checkpointing_enable", None)
            (enable or self.model.gradient_checkpointing_enable)()
        if pos_interpolation == "legacy":  # the instance attribute replaces the library's method
            self.model.embeddings.interpolate_pos_encoding = legacy_pos_interpolation(self.model.embeddings, patch)
        self.out_dim = int(self.model.config.hidden_size)
        self.grid_size = (int(image_size) // patch, int(image_size) // patch)  # patch tokens after CLS
        self.set_freeze(freeze)


def legacy_pos_interpolation(embeddings: nn.Module, patch: int) -> Callable[[Tensor, int, int], Tensor]:
    """transformers 4.35's ``ViTEmbeddings.interpolate_pos_encoding`` for ``embeddings`` (holding
    ``position_embeddings`` (1, 1 + n², D)) as a picklable callable: (tokens (B, 1 + h·w, D), height,
    width) -> (1, 1 + h·w, D). Unchanged when the patch count and the table agree on a square image;
    else the n×n table is resized bicubically (align_corners=False) with scale factors
    ((height/patch + 0.1)/n, (width/patch + 0.1)/n)."""
    return functools.partial(_legacy_interpolate, embeddings, patch)


def _legacy_interpolate(embeddings: nn.Module, patch: int, tokens: Tensor, height: int, width: int) -> Tensor:
    table = embeddings.position_embeddings
    n_tok, n_pos = tokens.shape[1] - 1, table.shape[1] - 1
    if n_tok == n_pos and height == width:
        return table
    side, dim = int(math.sqrt(n_pos)), table.shape[-1]
    h0, w0 = height // patch + 0.1, width // patch + 0.1
    grid = table[:, 1:].reshape(1, side, side, dim).permute(0, 3, 1, 2)
    grid = F.interpolate(grid, scale_factor=(h0 / math.sqrt(n_pos), w0 / math.sqrt(n_pos)), mode="bicubic",
                         align_corners=False)
    return torch.cat([table[:, :1], grid.permute(0, 2, 3, 1).reshape(1, -1, dim)], 1)


def _load_vit(model_cls, pretrained: str, local_files_only: bool):
    path = os.path.expanduser(pretrained)
    if os.path.isdir(path) and not os.path.exists(os.path.join(path, "config.json")):
        raise FileNotFoundError(f"ViT weights folder {path} has no config.json; expected a Hugging Face snapshot "
                                "(config.json + model.safetensors)")
    try:
        return model_cls.from_pretrained(path if os.path.isdir(path) else pretrained, add_pooling_layer=False,
                                         local_files_only=local_files_only)
    except (OSError, ValueError) as exc:
        hub_id = pretrained if not os.path.isabs(path) else "facebook/dino-vitb16"
        raise FileNotFoundError(
            f"ViT weights {pretrained!r} not found locally ({type(exc).__name__}). Download them once with "
            f"`huggingface-cli download {hub_id} --local-dir DIR` and set model.encoder.pretrained=DIR, or set "
            "model.encoder.pretrained=null for random init (TripoSR's weights: model.pretrained_triposr=DIR)"
        ) from exc


class GEGLU(nn.Module):
    """Gated GELU feed-forward: ``proj`` (dim -> 2·hidden) split into value and gate, value·gelu(gate),
    then ``out`` (hidden -> dim). x (…, dim) -> (…, dim)."""

    def __init__(self, dim: int, mlp_ratio: float = 4.0):
        super().__init__()
        hidden = int(dim * mlp_ratio)
        self.proj = nn.Linear(dim, 2 * hidden)
        self.out = nn.Linear(hidden, dim)

    def forward(self, x: Tensor) -> Tensor:
        value, gate = self.proj(x).chunk(2, dim=-1)
        return self.out(value * F.gelu(gate))


class GEGLUBlock(TransformerBlock):
    """The project's pre-norm block (self-attention, cross-attention, MLP) with a GEGLU MLP, as in
    TripoSR's ``BasicTransformerBlock`` (no q/k/v bias, output-projection bias, LayerNorm eps 1e-5).
    x (B, L, dim), context (B, Lc, context_dim) -> (B, L, dim)."""

    def __init__(self, dim: int, heads: int, head_dim: int, context_dim: int, mlp_ratio: float = 4.0):
        super().__init__(dim, heads, head_dim, context_dim=context_dim, mlp_ratio=mlp_ratio)
        self.mlp = GEGLU(dim, mlp_ratio)


@register("triplane_decoder", "triposr")
class TripoSRTriplaneTransformer(TriplaneTokenDecoder):
    """TripoSR's triplane tokenizer + ``Transformer1D`` backbone + ``TriplaneUpsampleNetwork``.

    Args (TripoSR's config.yaml values in brackets):
        cross_attention_dim: image token width [768]; filled from the encoder when omitted.
        plane_size: P [32]; channels: token width C [1024]; num_layers [16]; num_heads [16];
        head_dim [64] (inner width num_heads·head_dim [1024]); norm_groups: GroupNorm groups [32];
        out_channels: triplane channels after the upsampler [40]; upsample: kernel = stride [2];
        mlp_ratio: GEGLU hidden width / inner width [4]; gradient_checkpointing (memory only).

    forward(context (B, L, cross_attention_dim), query_bias (B, 3·P², C) or None)
        -> triplanes (B, 3, out_channels, P·upsample, P·upsample), planes xy, xz, yz.
    """

    def __init__(self, cross_attention_dim: int, plane_size: int = 32, channels: int = 1024, num_layers: int = 16,
                 num_heads: int = 16, head_dim: int = 64, norm_groups: int = 32, out_channels: int = 40,
                 upsample: int = 2, mlp_ratio: float = 4.0, gradient_checkpointing: bool = False):
        super().__init__()
        if upsample < 1 or channels % norm_groups:
            raise ConfigError(f"triposr decoder: need upsample >= 1 and channels ({channels}) divisible by "
                              f"norm_groups ({norm_groups}); got upsample {upsample}")
        inner = num_heads * head_dim
        # token n = (plane, row, column) row-major, as TripoSR's "(Np Hp Wp)" flattening
        self._init_tokens(plane_size, channels, out_channels, upsample, gradient_checkpointing)
        self.norm_in = nn.GroupNorm(norm_groups, channels, eps=1e-6)
        self.proj_in = nn.Linear(channels, inner)
        self.blocks = nn.ModuleList(GEGLUBlock(inner, num_heads, head_dim, cross_attention_dim, mlp_ratio)
                                    for _ in range(num_layers))
        self.proj_out = nn.Linear(inner, channels)
        self.upsampler = self._make_upsampler()

    def forward(self, context: Tensor, query_bias: Optional[Tensor] = None) -> Tensor:
        x = self.query_tokens(context.shape[0], query_bias)
        # GroupNorm over (channel group × every token), as on TripoSR's (B, C, L) layout
        h = self.proj_in(self.norm_in(x.transpose(1, 2)).transpose(1, 2))
        h = self.run_blocks(self.blocks, h, context)
        return self.upsample_planes(self.proj_out(h) + x)  # residual around the whole stack


__all__ = ["DINO_VITB16", "DinoViTEncoder", "legacy_pos_interpolation", "GEGLU", "GEGLUBlock", "TripoSRTriplaneTransformer"]
