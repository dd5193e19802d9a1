"""Input-image normalisation shared by training and inference (paper: "the mouse centroid is
aligned with the image center and normalized to a consistent scale").

The transform is a pixel-space similarity ``A`` (3,3): a source pixel ``p`` (continuous
coordinates, pixel ``i`` spans ``[i, i+1]``) lands at ``A · p`` in the output image. A camera
``(K, R, t)`` that saw the source image sees the output image as ``(A · K, R, t)``, see
:func:`transform_intrinsics`; training targets keep their original cameras because the scene
is already centred at the world origin.
"""

from __future__ import annotations

from typing import Optional, Sequence, Tuple, Union

import torch
import torch.nn.functional as F
from torch import Tensor

from ..errors import InputError

Color = Union[float, Sequence[float], Tensor]


def mask_centroid_extent(mask: Tensor, threshold: float = 0.5) -> Tuple[Tensor, Tensor]:
    """Centroid and bounding extent of a mask.

    Args:
        mask: (N,H,W,1) or (N,H,W) in [0,1].
    Returns:
        centroid: (N,2) mask-weighted mean of pixel centres (x, y), continuous pixel coords.
        extent: (N,) the longer side of the bounding box of ``mask > threshold`` in pixels.
    """
    m = mask[..., 0] if mask.dim() == 4 else mask
    n, h, w = m.shape
    m = m.float()
    fg = m > threshold
    if not bool(fg.flatten(1).any(1).all()):
        empty = (~fg.flatten(1).any(1)).nonzero().flatten().tolist()
        raise InputError(f"preprocess_input: mask of image(s) {empty} is empty (no pixel > {threshold}); "
                         "cannot centre an object that is not there")
    ys = torch.arange(h, dtype=torch.float32, device=m.device) + 0.5
    xs = torch.arange(w, dtype=torch.float32, device=m.device) + 0.5
    weight = m * fg
    total = weight.flatten(1).sum(1)
    cx = (weight.sum(1) * xs).sum(1) / total
    cy = (weight.sum(2) * ys).sum(1) / total
    rows, cols = fg.any(2), fg.any(1)  # (N,H), (N,W)

    def span(occ: Tensor) -> Tensor:
        idx = torch.arange(occ.shape[1], device=occ.device).expand_as(occ)
        lo = torch.where(occ, idx, occ.shape[1]).min(1).values
        hi = torch.where(occ, idx, -1).max(1).values
        return (hi - lo + 1).float()

    extent = torch.maximum(span(rows), span(cols))
    return torch.stack([cx, cy], -1), extent


def similarity_matrix(centroid: Tensor, extent: Tensor, out_size: Tuple[int, int], fraction: float) -> Tensor:
    """(N,3,3) ``A`` mapping ``centroid`` to the output centre and ``extent`` to ``fraction`` of the
    shorter output side: ``A · p = s (p - c) + centre`` with ``s = fraction · min(H', W') / extent``."""
    h, w = out_size
    s = fraction * min(h, w) / extent.clamp_min(1.0)
    A = torch.zeros(centroid.shape[0], 3, 3, dtype=torch.float32, device=centroid.device)
    A[:, 0, 0] = s
    A[:, 1, 1] = s
    A[:, 0, 2] = w / 2 - s * centroid[:, 0]
    A[:, 1, 2] = h / 2 - s * centroid[:, 1]
    A[:, 2, 2] = 1.0
    return A


def warp_affine(image: Tensor, A: Tensor, out_size: Tuple[int, int], fill: Color = 0.0,
                mode: str = "bilinear") -> Tensor:
    """Resample ``image`` (N,H,W,C) so that output pixel ``q`` takes the source value at ``A⁻¹ q``;
    pixels that fall outside the source get ``fill`` (scalar or (C,)). Returns (N,H',W',C)."""
    n, h, w, c = image.shape
    ho, wo = out_size
    Ainv = torch.linalg.inv(A.double()).float()
    ys = torch.arange(ho, dtype=torch.float32, device=image.device) + 0.5
    xs = torch.arange(wo, dtype=torch.float32, device=image.device) + 0.5
    gy, gx = torch.meshgrid(ys, xs, indexing="ij")
    q = torch.stack([gx, gy, torch.ones_like(gx)], -1).reshape(1, -1, 3)
    p = torch.einsum("nij,npj->npi", Ainv, q.expand(n, -1, -1))[..., :2]
    # continuous pixel coords -> grid_sample's [-1, 1] with align_corners=False (edges at ±1)
    grid = torch.stack([p[..., 0] / w * 2 - 1, p[..., 1] / h * 2 - 1], -1).reshape(n, ho, wo, 2)
    src = image.permute(0, 3, 1, 2).float()
    ones = torch.ones_like(src[:, :1])
    out = F.grid_sample(torch.cat([src, ones], 1), grid, mode=mode, padding_mode="zeros", align_corners=False)
    val, cover = out[:, :c], out[:, c:]
    fill_t = torch.as_tensor(fill, dtype=torch.float32, device=image.device).reshape(1, -1, 1, 1)
    out = val + (1 - cover) * fill_t  # zero padding blended towards ``fill`` at the border
    return out.permute(0, 2, 3, 1)


def preprocess_input(image: Tensor, mask: Tensor, fraction: float = 0.75,
                     out_size: Optional[Tuple[int, int]] = None, background: Color = 1.0,
                     apply_mask: bool = False, threshold: float = 0.5) -> Tuple[Tensor, Tensor, Tensor]:
    """Move the mask centroid to the image centre and scale the mask's bounding extent to
    ``fraction`` of the image side. Used identically for training inputs and at inference.

    Args:
        image: (H,W,C) or (N,H,W,C) float in [0,1].
        mask: (H,W,1), (H,W), or the batched (N,...) forms, in [0,1].
        fraction: target longer bounding-box side / shorter output side.
        out_size: (H', W') of the output; default the input size.
        background: fill colour for pixels that come from outside the source image
            (and, with ``apply_mask``, for the whole background).
        apply_mask: composite the image over ``background`` with the mask before warping.
    Returns:
        image (…,H',W',C), mask (…,H',W',1) and the pixel transform ``A`` (…,3,3): output pixel
        = A · source pixel; the input camera's intrinsics become ``A · K``.
    """
    batched = image.dim() == 4
    if image.dim() not in (3, 4):
        raise ValueError(f"preprocess_input: image must be (H,W,C) or (N,H,W,C), got {tuple(image.shape)}")
    img = image if batched else image.unsqueeze(0)
    m = mask if batched else mask.unsqueeze(0)
    if m.dim() == 3:
        m = m.unsqueeze(-1)
    if m.shape[:3] != img.shape[:3] or m.shape[-1] != 1:
        raise ValueError(f"preprocess_input: mask {tuple(mask.shape)} does not match image {tuple(image.shape)}")
    m = m.float()
    size = tuple(out_size) if out_size is not None else (img.shape[1], img.shape[2])
    centroid, extent = mask_centroid_extent(m, threshold)
    A = similarity_matrix(centroid, extent, size, fraction)
    img = img.float()
    if apply_mask:
        bg = torch.as_tensor(background, dtype=torch.float32, device=img.device)
        img = img * m + (1 - m) * bg
    out_img = warp_affine(img, A, size, fill=background).clamp(0, 1)
    out_mask = warp_affine(m, A, size, fill=0.0).clamp(0, 1)
    if not batched:
        return out_img[0], out_mask[0], A[0]
    return out_img, out_mask, A


def transform_intrinsics(K: Tensor, A: Tensor) -> Tensor:
    """Intrinsics of a camera after the pixel transform: ``K' = A · K`` (…,3,3)."""
    return A.to(K.dtype) @ K


def invert_points(points: Tensor, A: Tensor) -> Tensor:
    """Map output pixel coords (…,P,2) back to source pixel coords with ``A⁻¹``."""
    Ainv = torch.linalg.inv(A.double()).to(points.dtype)
    return points @ Ainv[..., :2, :2].transpose(-1, -2) + Ainv[..., None, :2, 2]


__all__ = ["preprocess_input", "mask_centroid_extent", "similarity_matrix", "warp_affine",
           "transform_intrinsics", "invert_points"]
