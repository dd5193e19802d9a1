"""``GaussianRenderer``: one interface over the torch and gsplat backends (registry kind ``splatter``, key
``gaussians``; the ``renderer`` key ``gaussians`` splats meshes through it, :mod:`.mesh_splat`)."""

from __future__ import annotations

from typing import Dict, Optional, Union

import torch
from torch import Tensor, nn

from ...errors import ConfigError
from ...cameras import Cameras
from ...registry import register
from .gsplat_backend import gsplat_available, rasterize_gsplat
from .projection import EPS2D
from .rasterize import rasterize_torch

BACKENDS = ("auto", "torch", "gsplat")


def resolve_backend(backend: str, device: torch.device) -> str:
    """'auto' -> 'gsplat' on CUDA when gsplat is importable, else 'torch'."""
    if backend not in BACKENDS:
        raise ConfigError(f"unknown Gaussian backend {backend!r}; choose one of {', '.join(BACKENDS)}")
    if backend == "auto":
        return "gsplat" if device.type == "cuda" and gsplat_available() else "torch"
    if backend == "gsplat" and not gsplat_available():
        raise ConfigError("backend 'gsplat' needs the gsplat package and a CUDA device (pip install gsplat)")
    return backend


def _check(means: Tensor, quats: Tensor, scales: Tensor, opacities: Tensor, colors: Tensor) -> None:
    n = means.shape[0]
    want = {"means": (means, (n, 3)), "quats": (quats, (n, 4)), "scales": (scales, (n, 3)),
            "opacities": (opacities, (n,))}
    for name, (x, shape) in want.items():
        if tuple(x.shape) != shape:
            raise ValueError(f"Gaussians: {name} must be {shape}, got {tuple(x.shape)}")
    if colors.dim() != 2 or colors.shape[0] != n or colors.shape[1] < 1:
        raise ValueError(f"Gaussians: colors must be (N, C) with N={n}, got {tuple(colors.shape)}")


@register("splatter", "gaussians")
class GaussianRenderer(nn.Module):
    """Differentiable 3D Gaussian splatting.

    Args:
        backend: "auto" | "torch" | "gsplat".
        tile_size: tile edge in pixels (binning granularity).
        alpha_max: per-splat alpha clamp (torch backend; gsplat uses 0.999).
        eps2d: low-pass dilation added to the 2D covariance diagonal.
        max_entries: pixels × list slots per compositing chunk (torch backend memory bound).
        antialiased: gsplat's "antialiased" rasterize mode (Mip-Splatting's 2D filter): each splat's
            opacity is scaled by sqrt(det Σ2d / det(Σ2d + eps2d·I)), so the dilation smooths sub-pixel
            splats without growing their weight (no silhouette growth); false: classic 3DGS.
        background: default background colour (C,) or None.
    """

    def __init__(self, backend: str = "auto", tile_size: int = 16, alpha_max: float = 0.99, eps2d: float = EPS2D,
                 max_entries: int = 1 << 22, background: Optional[list] = None, antialiased: bool = False) -> None:
        super().__init__()
        if backend not in BACKENDS:
            raise ConfigError(f"unknown Gaussian backend {backend!r}; choose one of {', '.join(BACKENDS)}")
        if tile_size < 1 or not 0 < alpha_max < 1:
            raise ConfigError(f"need tile_size >= 1 and 0 < alpha_max < 1, got {tile_size}, {alpha_max}")
        self.backend, self.tile_size, self.alpha_max = backend, int(tile_size), float(alpha_max)
        self.eps2d, self.max_entries, self.antialiased = float(eps2d), int(max_entries), bool(antialiased)
        self.background = None if background is None else torch.as_tensor(background, dtype=torch.float32)

    def forward(self, means: Tensor, quats: Tensor, scales: Tensor, opacities: Tensor, colors: Tensor,
                cameras: Union[Cameras, Tensor], Ks: Optional[Tensor] = None, width: Optional[int] = None,
                height: Optional[int] = None, near: Optional[float] = None, far: Optional[float] = None,
                backgrounds: Optional[Tensor] = None, backend: Optional[str] = None) -> Dict[str, Tensor]:
        """Render.

        Args:
            means (N,3); quats (N,4) wxyz; scales (N,3); opacities (N,); colors (N,C) (C >= 3 for
                RGB plus any extra feature channels, e.g. a geodesic embedding).
            cameras: a :class:`Cameras` (K, R, t, size, near/far taken from it; lens distortion is
                ignored) or viewmats (B,4,4) world-to-camera with ``Ks`` (B,3,3), ``width``, ``height``.
            backgrounds: (C,) or (B,C); default the renderer's ``background``.
        Returns:
            colors (B,H,W,C), alpha (B,H,W,1), depth (B,H,W,1) expected depth, radii (B,N), means2d (B,N,2).
        """
        if isinstance(cameras, Cameras):
            viewmats, Ks = cameras.viewmats, cameras.K
            width, height = cameras.width, cameras.height
            near = cameras.near if near is None else near
            far = cameras.far if far is None else far
        else:
            viewmats = cameras
            if Ks is None or width is None or height is None:
                raise ValueError("with viewmats (B,4,4) also pass Ks (B,3,3), width and height")
        if viewmats.dim() != 3 or viewmats.shape[1:] != (4, 4) or Ks.shape != (viewmats.shape[0], 3, 3):
            raise ValueError(f"need viewmats (B,4,4) and Ks (B,3,3), got {tuple(viewmats.shape)}, {tuple(Ks.shape)}")
        _check(means, quats, scales, opacities, colors)
        dt, dev = means.dtype, means.device
        viewmats, Ks = viewmats.to(dev, dt), Ks.to(dev, dt)
        if backgrounds is None and self.background is not None:
            backgrounds = self.background.to(dev, dt)
        fn = rasterize_gsplat if resolve_backend(backend or self.backend, dev) == "gsplat" else rasterize_torch
        return fn(means, quats, scales, opacities, colors, viewmats, Ks, int(width), int(height),
                  near=0.01 if near is None else float(near), far=1e10 if far is None else float(far),
                  backgrounds=backgrounds, tile_size=self.tile_size, alpha_max=self.alpha_max, eps2d=self.eps2d,
                  max_entries=self.max_entries, antialiased=self.antialiased)
