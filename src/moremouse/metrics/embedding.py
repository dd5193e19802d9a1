"""Scores of the rendered geodesic-embedding image (not in the paper's tables; issue #12).

* **Embedding PSNR** (``emb_psnr``): PSNR of the predicted embedding image against the ground-truth
  one over the pixels inside the ground-truth mask only (the white background would otherwise
  dominate the score, as it does for RGB PSNR).
* **Correspondence error** (``corr_mm``): every ground-truth foreground pixel's predicted embedding
  colour is looked up among the body's per-vertex embedding colours (nearest neighbour in
  embedding space); the distance between that vertex, at its posed position in the scene, and the
  true surface point seen by the pixel (the ground-truth depth unprojected through the camera)
  is the pixel's error, in millimetres (scene units × ``mm_per_unit``). A pixel whose prediction is
  background gets the vertex nearest to the background colour: missing the mouse counts as a
  wrong correspondence, not as an excluded pixel. ``correspondence_error`` on the *ground-truth*
  embedding gives the floor of the measure (8-bit colours, the nearest-vertex snap, several
  surface points sharing a colour).

Functions are per image, ``(B,)`` out, on channel-last tensors as :mod:`.image`.
"""

from __future__ import annotations

import math
from typing import Optional

import torch
from torch import Tensor

from ..cameras import Cameras

#: embedding metrics and their direction (beside :data:`moremouse.metrics.image.METRIC_KEYS`)
EMBEDDING_KEYS = ("emb_psnr", "corr_mm")


def masked_psnr(pred: Tensor, target: Tensor, mask: Tensor, threshold: float = 0.5) -> Tensor:
    """(B,H,W,C) x2, mask (B,H,W[,1]) -> (B,) PSNR (data range 1) over the pixels with mask >
    threshold; NaN for an image without such pixels, +inf for an exact match. Computed in float32,
    or in float64 when an image is float64."""
    if pred.shape != target.shape or pred.dim() != 4:
        raise ValueError(f"masked_psnr: expected two (B,H,W,C) images of one shape, got {tuple(pred.shape)} "
                         f"and {tuple(target.shape)}")
    dt = torch.promote_types(torch.promote_types(pred.dtype, target.dtype), torch.float32)
    m = (mask.reshape(pred.shape[:3]) > threshold).to(dt)[..., None]
    count = m.sum((1, 2, 3)) * pred.shape[-1]
    mse = (((pred.to(dt) - target.to(dt)) ** 2) * m).sum((1, 2, 3)) / count.clamp_min(1)
    out = 10.0 * torch.log10(1.0 / mse.clamp_min(1e-20))
    out = torch.where(mse == 0, torch.full_like(out, math.inf), out)
    return torch.where(count > 0, out, torch.full_like(out, math.nan))


def unproject_depth(depth: Tensor, cameras: Cameras) -> Tensor:
    """Camera-z depth (B,H,W[,1]) seen by B cameras -> (B,H,W,3) world points (rays through pixel
    centres; where depth is 0 the point is the camera centre)."""
    B, H, W = depth.shape[:3]
    if len(cameras) != B or (cameras.height, cameras.width) != (H, W):
        raise ValueError(f"unproject_depth: {B} depth maps of {W}x{H} need {B} cameras of that size, got "
                         f"{len(cameras)} of {cameras.width}x{cameras.height}")
    origins, dirs = cameras.to(depth.device).pixel_rays()
    # camera z of a unit ray direction: its dot with the camera's optical axis (row 3 of R)
    z_per_unit = torch.einsum("npi,ni->np", dirs, cameras.R[:, 2].to(depth))
    dist = depth.reshape(B, -1).to(dirs) / z_per_unit.clamp_min(1e-8)
    return (origins + dirs * dist[..., None]).reshape(B, H, W, 3)


def nearest_vertices(colors: Tensor, vertex_colors: Tensor, chunk: int = 8192) -> Tensor:
    """(P,E) query colours, (N,E) per-vertex colours -> (P,) index of the nearest vertex colour."""
    out = torch.empty(colors.shape[0], dtype=torch.long, device=colors.device)
    vc = vertex_colors.to(colors)
    for s in range(0, colors.shape[0], chunk):
        out[s:s + chunk] = torch.cdist(colors[s:s + chunk].float(), vc.float()).argmin(1)
    return out


def correspondence_error(pred_embedding: Tensor, target_mask: Tensor, true_points: Tensor,
                         vertex_colors: Tensor, vertex_positions: Tensor, mm_per_unit: float = 1.0,
                         threshold: float = 0.5) -> Tensor:
    """Mean correspondence error per image (module docstring).

    Args:
        pred_embedding: (B,H,W,E) predicted embedding image (composited like the ground truth).
        target_mask: (B,H,W[,1]) ground-truth mask; pixels > threshold are scored.
        true_points: (B,H,W,3) the surface point each pixel sees (e.g. :func:`unproject_depth`).
        vertex_colors: (N,E) the body's per-vertex embedding colours.
        vertex_positions: (N,3) the vertices at this frame's pose, in the frame of ``true_points``.
        mm_per_unit: millimetres per unit of the points (180 in the dense-view scene frame).
    Returns:
        (B,) mean error in mm over each image's scored pixels (NaN without any).
    """
    B = pred_embedding.shape[0]
    m = target_mask.reshape(pred_embedding.shape[:3]) > threshold
    out = torch.full((B,), math.nan, dtype=torch.float64)
    for b in range(B):
        if not m[b].any():
            continue
        idx = nearest_vertices(pred_embedding[b][m[b]], vertex_colors)
        err = (vertex_positions.to(true_points)[idx] - true_points[b][m[b]]).norm(dim=-1)
        out[b] = float(err.double().mean()) * float(mm_per_unit)
    return out


__all__ = ["EMBEDDING_KEYS", "masked_psnr", "unproject_depth", "nearest_vertices", "correspondence_error"]
