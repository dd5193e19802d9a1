"""gsplat CUDA backend behind the same interface as :func:`rasterize_torch`."""

from __future__ import annotations

import importlib.util
from typing import Dict, Optional

import torch
from torch import Tensor

from ...errors import ConfigError
from .projection import EPS2D
from .rasterize import composite_background


def gsplat_available() -> bool:
    """True when gsplat is importable and CUDA is present (its rasteriser is CUDA-only)."""
    return torch.cuda.is_available() and importlib.util.find_spec("gsplat") is not None


def rasterize_gsplat(means: Tensor, quats: Tensor, scales: Tensor, opacities: Tensor, colors: Tensor,
                     viewmats: Tensor, Ks: Tensor, width: int, height: int, near: float = 0.01, far: float = 1e10,
                     backgrounds: Optional[Tensor] = None, tile_size: int = 16, eps2d: float = EPS2D,
                     antialiased: bool = False, **_: object) -> Dict[str, Tensor]:
    """``gsplat.rasterization`` in "RGB+ED" mode. gsplat clamps alpha at 0.999 (the torch backend's
    ``alpha_max`` argument is accepted and ignored); background compositing is done here so that
    the depth channel never sees it."""
    if means.device.type != "cuda":
        raise ConfigError("the gsplat backend needs CUDA tensors; use backend='torch' on CPU")
    from gsplat import rasterization

    C = colors.shape[-1]
    img, alpha, meta = rasterization(means, quats, scales, opacities, colors, viewmats, Ks, width, height,
                                     near_plane=near, far_plane=far, eps2d=eps2d, tile_size=tile_size,
                                     render_mode="RGB+ED", packed=False,
                                     rasterize_mode="antialiased" if antialiased else "classic")
    rgb = composite_background(img[..., :C], alpha, backgrounds)
    return {"colors": rgb, "alpha": alpha, "depth": img[..., C:C + 1], "radii": meta["radii"],
            "means2d": meta["means2d"]}
