"""Differentiable barycentrics at visible pixels, attribute interpolation and texture lookup.

The hard pass (:func:`.raster.rasterize`) only decides *which* face each pixel sees; everything
here is recomputed from the projected vertices with autograd, so gradients reach vertex
positions and attributes.
"""

from __future__ import annotations

from typing import Optional, Tuple

import torch
import torch.nn.functional as F
from torch import Tensor


def _cross(a: Tensor, b: Tensor) -> Tensor:
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def screen_barycentrics(xy_f: Tensor, p: Tensor) -> Tensor:
    """Screen-space (affine) barycentrics of points in triangles, from vertex differences
    (well conditioned in float32 far from the image origin).

    Args:
        xy_f: (..., 3, 2) triangle vertices; p: (..., 2) points.
    Returns:
        (..., 3) barycentrics (unbounded outside the triangle).
    """
    d = xy_f - p.unsqueeze(-2)  # (...,3,2) vertex - point
    area2 = _cross(xy_f[..., 1, :] - xy_f[..., 0, :], xy_f[..., 2, :] - xy_f[..., 0, :])
    w = torch.stack([_cross(d[..., 1, :], d[..., 2, :]), _cross(d[..., 2, :], d[..., 0, :]),
                     _cross(d[..., 0, :], d[..., 1, :])], -1)
    return w / area2.unsqueeze(-1)


def perspective_correct(w: Tensor, z_f: Tensor) -> Tuple[Tensor, Tensor]:
    """Screen barycentrics w (...,3) and vertex depths z_f (...,3) -> perspective-correct
    barycentrics (...,3) and interpolated depth (...)."""
    q = w / z_f
    zinv = q.sum(-1)
    return q / zinv.unsqueeze(-1), 1.0 / zinv


def pixel_xy(idx: Tensor, pixel_center: float, dtype: torch.dtype) -> Tensor:
    """(P,3) (n, row, col) indices of covered pixels (``nonzero()`` of an (N,H,W) mask) -> (P,2)
    coordinates (x, y) of their centres, ``pixel_center`` (0.5 or 0) past the integer corner.
    (Flat ray-pixel indices have :func:`moremouse.models.rays.pixel_centers`.)"""
    return torch.stack([idx[:, 2], idx[:, 1]], -1).to(dtype) + pixel_center


def visible_samples(xy: Tensor, z: Tensor, gfaces: Tensor, gbuf: Tensor, pixel_center: float):
    """Differentiable barycentrics at every covered pixel.

    Args:
        xy: (N,V,2) projected vertices; z: (N,V) depths; gfaces: (N*F,3) flat face indices;
        gbuf: (N,H,W) flat face id (-1 empty).
    Returns:
        vis (N,H,W) bool, g (P,) flat face ids, bary (P,3) perspective-correct, depth (P,).
    """
    vis = gbuf >= 0
    idx = vis.nonzero()
    g = gbuf[vis]
    vf = gfaces[g]  # (P,3)
    xy_f = xy.reshape(-1, 2)[vf]
    z_f = z.reshape(-1)[vf]
    w = screen_barycentrics(xy_f, pixel_xy(idx, pixel_center, xy.dtype))
    bary, depth = perspective_correct(w, z_f)
    return vis, g, bary, depth


def scatter_image(values: Tensor, vis: Tensor) -> Tensor:
    """(P,C) values at the True pixels of vis (N,H,W) -> (N,H,W,C), zeros elsewhere."""
    out = values.new_zeros(*vis.shape, values.shape[-1])
    out[vis] = values
    return out


def perspective_barycentrics(xy: Tensor, z: Tensor, gfaces: Tensor, gbuf: Tensor,
                             pixel_center: float) -> Tuple[Tensor, Tensor]:
    """Full-image barycentrics (N,H,W,3) and depth (N,H,W) (zeros where empty)."""
    vis, _, bary, depth = visible_samples(xy, z, gfaces, gbuf, pixel_center)
    return scatter_image(bary, vis), scatter_image(depth[:, None], vis)[..., 0]


def batch_attribute(attr: Tensor, n: int, v: int, name: str) -> Tensor:
    """(V,C) shared or (N,V,C) per-camera vertex attribute -> flat (N*V, C)."""
    if attr.dim() == 1:
        attr = attr[:, None]
    if attr.dim() == 2 and attr.shape[0] == v:
        return attr.unsqueeze(0).expand(n, -1, -1).reshape(n * v, -1)
    if attr.dim() == 3 and attr.shape[:2] == (n, v):
        return attr.reshape(n * v, -1)
    raise ValueError(f"{name} must be (V={v},C) or (N={n},V={v},C), got {tuple(attr.shape)}")


def interpolate(attr_flat: Tensor, vert_idx: Tensor, bary: Tensor) -> Tensor:
    """Barycentric blend: attr_flat (M,C), vert_idx (P,3) rows of attr_flat, bary (P,3) -> (P,C)."""
    return torch.einsum("pk,pkc->pc", bary.to(attr_flat.dtype), attr_flat[vert_idx])


def sample_texture(texture: Tensor, uv: Tensor, cam: Optional[Tensor] = None) -> Tensor:
    """Bilinear texture lookup, v up (v = 1 is the texture's top row).

    Args:
        texture: (H,W,C) shared or (N,H,W,C) per-camera texture.
        uv: (P,2) texture coordinates in [0,1]; cam: (P,) camera of each sample (per-camera textures).
    Returns:
        (P,C) colours (border-clamped outside [0,1]).
    """
    grid = torch.stack([uv[:, 0] * 2 - 1, 1 - uv[:, 1] * 2], -1).to(texture.dtype)
    if texture.dim() == 3:
        out = F.grid_sample(texture.permute(2, 0, 1)[None], grid[None, None], mode="bilinear",
                            padding_mode="border", align_corners=False)
        return out[0, :, 0].t()
    if texture.dim() != 4 or cam is None:
        raise ValueError(f"texture must be (H,W,C) or (N,H,W,C), got {tuple(texture.shape)}")
    out = uv.new_zeros(uv.shape[0], texture.shape[-1]).to(texture.dtype)
    for n in range(texture.shape[0]):  # one grid_sample per camera; N is small
        sel = cam == n
        if sel.any():
            o = F.grid_sample(texture[n].permute(2, 0, 1)[None], grid[sel][None, None], mode="bilinear",
                              padding_mode="border", align_corners=False)
            out = out.index_put((sel.nonzero().squeeze(1),), o[0, :, 0].t())
    return out
