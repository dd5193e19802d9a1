"""Pure-torch tile rasteriser (CPU and CUDA): projection -> tile binning -> chunked compositing."""

from __future__ import annotations

from typing import Dict, Optional

import torch
from torch import Tensor

from .binning import bin_gaussians
from .composite import composite_tiles
from .projection import EPS2D, covariance_3d, project_gaussians


def _tile_grid(tiles: Tensor, tiles_x: int, per_image: int, tile_size: int, dtype: torch.dtype):
    """(T,) flat tile ids -> pixel-centre xs (T,S) of the tile's columns and ys (T,S) of its rows."""
    local = tiles % per_image
    o = torch.arange(tile_size, device=tiles.device, dtype=dtype) + 0.5
    xs = (local % tiles_x).to(dtype)[:, None] * tile_size + o
    ys = (local // tiles_x).to(dtype)[:, None] * tile_size + o
    return xs, ys


def composite_background(colors: Tensor, alpha: Tensor, backgrounds: Optional[Tensor]) -> Tensor:
    """colors (B,H,W,C) premultiplied + (1 - alpha) · backgrounds ((C,) or (B,C))."""
    if backgrounds is None:
        return colors
    bg = torch.as_tensor(backgrounds, dtype=colors.dtype, device=colors.device)
    if bg.dim() == 1:
        bg = bg.expand(colors.shape[0], -1)
    if bg.shape != (colors.shape[0], colors.shape[-1]):
        raise ValueError(f"backgrounds must be (C,) or (B,C) with C={colors.shape[-1]}, got {tuple(bg.shape)}")
    return colors + (1 - alpha) * bg[:, None, None, :]


def rasterize_torch(means: Tensor, quats: Tensor, scales: Tensor, opacities: Tensor, colors: Tensor,
                    viewmats: Tensor, Ks: Tensor, width: int, height: int, near: float = 0.01, far: float = 1e10,
                    backgrounds: Optional[Tensor] = None, tile_size: int = 16, alpha_max: float = 0.99,
                    eps2d: float = EPS2D, max_entries: int = 1 << 22, antialiased: bool = False) -> Dict[str, Tensor]:
    """Render N Gaussians into B cameras.

    Args:
        means (N,3), quats (N,4) wxyz, scales (N,3), opacities (N,), colors (N,C);
        viewmats (B,4,4) world-to-camera, Ks (B,3,3).
        antialiased: scale each splat's opacity by its :attr:`Projected.compensation` (gsplat's
            ``rasterize_mode="antialiased"``).
    Returns:
        dict with ``colors`` (B,H,W,C), ``alpha`` (B,H,W,1), ``depth`` (B,H,W,1) expected depth
        Σwz / Σw (0 where nothing is hit), ``radii`` (B,N), ``means2d`` (B,N,2), ``num_intersections``.
    """
    B, N, C = viewmats.shape[0], means.shape[0], colors.shape[-1]
    proj = project_gaussians(means, covariance_3d(quats, scales), viewmats, Ks, width, height, near, far, eps2d)
    bins = bin_gaussians(proj.means2d, proj.radii, proj.depths, width, height, tile_size, max_entries)
    per_image = bins.tiles_x * bins.tiles_y
    P = tile_size * tile_size
    m_flat = proj.means2d.reshape(B * N, 2)
    c_flat = proj.conics.reshape(B * N, 3)
    d_flat = proj.depths.reshape(B * N, 1)
    r_flat = proj.radii.reshape(B * N).to(means.dtype)
    o_flat = (opacities * proj.compensation if antialiased else opacities.expand(B, N)).reshape(B * N)
    tiles, pieces = [], []
    for ch in bins.chunks:
        g = ch.gauss
        feats = torch.cat([colors[g % N], d_flat[g]], -1)  # (T,K,C+1): colour + depth channel
        xs, ys = _tile_grid(ch.tiles, bins.tiles_x, per_image, tile_size, means.dtype)
        out, acc = composite_tiles(xs, ys, m_flat[g], c_flat[g], o_flat[g], feats, r_flat[g],
                                   ch.pad, alpha_max)
        tiles.append(ch.tiles)
        pieces.append(torch.cat([out, acc[..., None]], -1))
    buf = means.new_zeros(B * per_image, P, C + 2)
    if pieces:
        buf = buf.index_copy(0, torch.cat(tiles), torch.cat(pieces))
    else:
        # Nothing visible: keep the output attached to the graph so that backward() still works
        # (all gradients are then zero).
        buf = buf + 0.0 * (proj.means2d.sum() + opacities.sum() + colors.sum())
    img = buf.reshape(B, bins.tiles_y, bins.tiles_x, tile_size, tile_size, C + 2)
    img = img.permute(0, 1, 3, 2, 4, 5).reshape(B, bins.tiles_y * tile_size, bins.tiles_x * tile_size, C + 2)
    img = img[:, :height, :width]
    alpha = img[..., C + 1:]
    depth = img[..., C:C + 1] / alpha.clamp_min(1e-10)
    rgb = composite_background(img[..., :C], alpha, backgrounds)
    return {"colors": rgb, "alpha": alpha, "depth": depth, "radii": proj.radii, "means2d": proj.means2d,
            "num_intersections": bins.num_intersections}
