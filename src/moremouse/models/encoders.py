"""Image tokenizers (registry kind ``encoder``): images -> tokens (B, L, C_img).

Both encoders take images in [0, 1], channel-last (B, H, W, 3) as everywhere in moremouse or
channel-first (B, 3, H, W); they resize to ``image_size`` and apply ImageNet normalisation
themselves, so callers never normalise.
"""

from __future__ import annotations

import os
from typing import Any, Dict, Optional

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from ..errors import ConfigError
from ..registry import register
from .attention import TransformerBlock

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)

#: facebook/dinov2-base architecture (what the paper uses), for random-init builds.
DINOV2_BASE = dict(hidden_size=768, num_hidden_layers=12, num_attention_heads=12, mlp_ratio=4,
                   patch_size=14, image_size=518, layerscale_value=1.0, use_swiglu_ffn=False)


def to_channels_first(images: Tensor) -> Tensor:
    """(B, H, W, 3) or (B, 3, H, W) -> (B, 3, H, W). Channel-last wins when both could match."""
    if images.dim() != 4:
        raise ValueError(f"images must be (B,H,W,3) or (B,3,H,W), got shape {tuple(images.shape)}")
    if images.shape[-1] == 3:
        return images.permute(0, 3, 1, 2)
    if images.shape[1] == 3:
        return images
    raise ValueError(f"images must have 3 colour channels, got shape {tuple(images.shape)}")


class ImageEncoder(nn.Module):
    """Shared preprocessing: layout, resize to ``image_size``, ImageNet normalisation."""

    out_dim: int
    #: (h, w) of the row-major patch grid that ends the token sequence
    grid_size: tuple

    def __init__(self, image_size: Optional[int]):
        super().__init__()
        self.image_size = image_size
        self.register_buffer("mean", torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(IMAGENET_STD).view(1, 3, 1, 1), persistent=False)

    def preprocess(self, images: Tensor) -> Tensor:
        """images (B,H,W,3)/(B,3,H,W) in [0,1] -> normalised (B, 3, S, S)."""
        x = to_channels_first(images).to(self.mean.dtype)
        s = self.image_size
        if s is not None and tuple(x.shape[-2:]) != (s, s):
            x = F.interpolate(x, size=(s, s), mode="bilinear", align_corners=False, antialias=True)
        return (x - self.mean) / self.std


class HFImageEncoder(ImageEncoder):
    """An :class:`ImageEncoder` around a Hugging Face vision model ``self.model`` whose output is
    the last hidden state (CLS + patch tokens), with optional freezing.

    Subclasses build ``self.model`` and then call :meth:`set_freeze`; ``model_kwargs`` are extra
    keyword arguments of every ``self.model`` call.
    """

    model: nn.Module
    freeze: bool = False
    model_kwargs: Dict[str, Any] = {}

    def set_freeze(self, freeze: bool) -> None:
        """Keep the weights of ``self.model`` fixed (no grad, always eval mode) when ``freeze``."""
        self.freeze = freeze
        if freeze:
            self.model.requires_grad_(False)
            self.model.eval()

    def train(self, mode: bool = True) -> "HFImageEncoder":
        super().train(mode)
        if self.freeze:
            self.model.eval()
        return self

    def forward(self, images: Tensor) -> Tensor:
        """images (B,H,W,3)/(B,3,H,W) in [0,1] -> last hidden state (B, 1 + h·w, hidden_size)."""
        x = self.preprocess(images)
        with torch.set_grad_enabled(torch.is_grad_enabled() and not self.freeze):
            return self.model(pixel_values=x, **self.model_kwargs).last_hidden_state


@register("encoder", "dinov2")
class Dinov2Encoder(HFImageEncoder):
    """DINOv2 ViT (transformers ``Dinov2Model``); tokens = CLS + patch tokens of the last layer.

    Args:
        pretrained: local directory or hub id (paper: ``facebook/dinov2-base``); ``None`` builds
            the dinov2-base architecture (updated by ``config``) with random weights.
        image_size: input resolution (paper 378 -> 27×27 patches + CLS = 730 tokens of 768).
        freeze: keep the weights fixed (no grad, always eval mode).
        local_files_only: never download (hub ids must already be in the Hugging Face cache).
        config: ``Dinov2Config`` overrides for random init (e.g. fewer layers in tests).
    """

    def __init__(self, pretrained: Optional[str] = "facebook/dinov2-base", image_size: int = 378,
                 freeze: bool = False, local_files_only: bool = True, config: Optional[Dict[str, Any]] = None):
        super().__init__(image_size)
        from transformers import Dinov2Config, Dinov2Model

        if pretrained is None:
            self.model = Dinov2Model(Dinov2Config(**{**DINOV2_BASE, **(config or {})}))
        else:
            self.model = _load_dinov2(Dinov2Model, str(pretrained), local_files_only)
        self.out_dim = int(self.model.config.hidden_size)
        side = int(self.image_size) // int(self.model.config.patch_size)
        self.grid_size = (side, side)  # the patch tokens follow the CLS token, row-major
        self.set_freeze(freeze)  # forward: images -> (B, 1 + (S/14)², hidden_size)


def _load_dinov2(model_cls, pretrained: str, local_files_only: bool):
    if os.path.isdir(os.path.expanduser(pretrained)):
        pretrained = os.path.expanduser(pretrained)
        if not os.path.exists(os.path.join(pretrained, "config.json")):
            raise FileNotFoundError(f"DINOv2 weights folder {pretrained} has no config.json; expected a "
                                    "Hugging Face snapshot (config.json + model.safetensors)")
    try:
        return model_cls.from_pretrained(pretrained, local_files_only=local_files_only)
    except (OSError, ValueError) as exc:
        hub_id = pretrained if not os.path.isabs(pretrained) else "facebook/dinov2-base"
        raise FileNotFoundError(
            f"DINOv2 weights {pretrained!r} not found locally ({type(exc).__name__}). Download them once "
            f"with `huggingface-cli download {hub_id} --local-dir DIR` and set "
            f"model.encoder.pretrained=DIR, or set model.encoder.pretrained=null for random init"
        ) from exc


@register("encoder", "vit_tiny")
class ViTTinyEncoder(ImageEncoder):
    """Small randomly initialised ViT for CPU runs: patch embedding, CLS token, pre-norm blocks.

    images -> (B, 1 + (image_size/patch_size)², dim).
    """

    def __init__(self, image_size: int = 64, patch_size: int = 8, dim: int = 128, depth: int = 2,
                 heads: int = 4, mlp_ratio: float = 4.0):
        super().__init__(image_size)
        if image_size % patch_size:
            raise ConfigError(f"vit_tiny: image_size {image_size} must be a multiple of patch_size {patch_size}")
        if dim % heads:
            raise ConfigError(f"vit_tiny: dim {dim} must be divisible by heads {heads}")
        self.out_dim = dim
        self.patch = nn.Conv2d(3, dim, patch_size, stride=patch_size)
        n = (image_size // patch_size) ** 2
        self.grid_size = (image_size // patch_size, image_size // patch_size)  # patch tokens after CLS
        self.cls = nn.Parameter(torch.zeros(1, 1, dim))
        self.pos = nn.Parameter(torch.randn(1, 1 + n, dim) * 0.02)
        self.blocks = nn.ModuleList(TransformerBlock(dim, heads, dim // heads, mlp_ratio=mlp_ratio, qkv_bias=True)
                                    for _ in range(depth))
        self.norm = nn.LayerNorm(dim)

    def forward(self, images: Tensor) -> Tensor:
        x = self.patch(self.preprocess(images))  # (B, dim, h, w)
        x = x.flatten(2).transpose(1, 2)
        x = torch.cat([self.cls.expand(x.shape[0], -1, -1), x], 1) + self.pos
        for blk in self.blocks:
            x = blk(x)
        return self.norm(x)

