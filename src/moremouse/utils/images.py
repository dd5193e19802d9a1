"""Image helpers shared by previews, captures and validation grids: uint8 conversion, tiling, atomic PNG."""

from __future__ import annotations

import os
from typing import Optional, Sequence, Tuple, Union

import numpy as np

from .paths import atomic_path

ArrayLike = Union[np.ndarray, "torch.Tensor"]  # noqa: F821


def to_uint8(img: ArrayLike, rgb: bool = True) -> np.ndarray:
    """(H,W), (H,W,1) or (H,W,3) float in [0,1] (or uint8) -> (H,W,3) uint8.

    With ``rgb=False`` only the dtype changes (the channel layout is kept).
    """
    if hasattr(img, "detach"):
        img = img.detach().float().cpu().numpy()
    img = np.asarray(img)
    if img.dtype != np.uint8:
        img = (np.clip(img.astype(np.float32), 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)
    if not rgb:
        return img
    if img.ndim == 2:
        img = img[..., None]
    if img.shape[-1] == 1:
        img = np.repeat(img, 3, axis=-1)
    return img[..., :3]


def tile_grid(rows: Sequence[Sequence[ArrayLike]], pad: int = 2, pad_value: int = 255,
              size: Optional[Tuple[int, int]] = None, resample: str = "nearest") -> np.ndarray:
    """Rows of images -> one (H,W,3) uint8 grid.

    Every tile is resized to ``size`` = (h, w) (default: the first tile's size) with ``resample``
    ("nearest" or "bilinear"); tiles are separated and framed by ``pad`` pixels of ``pad_value``.
    """
    from PIL import Image

    filters = {"nearest": Image.NEAREST, "bilinear": Image.BILINEAR}
    if resample not in filters:
        raise ValueError(f"tile_grid: resample must be one of {sorted(filters)}, got {resample!r}")
    tiles = [[to_uint8(x) for x in row] for row in rows if len(row)]
    if not tiles:
        raise ValueError("tile_grid: no images")
    th, tw = size if size is not None else tiles[0][0].shape[:2]
    ncol = max(len(r) for r in tiles)
    grid = np.full((len(tiles) * (th + pad) + pad, ncol * (tw + pad) + pad, 3), pad_value, np.uint8)
    for i, row in enumerate(tiles):
        for j, t in enumerate(row):
            if t.shape[:2] != (th, tw):
                t = np.asarray(Image.fromarray(t).resize((tw, th), filters[resample]))
            y, x = pad + i * (th + pad), pad + j * (tw + pad)
            grid[y:y + th, x:x + tw] = t
    return grid


def save_png(path: os.PathLike, img: ArrayLike, keep_gray: bool = False, compress_level: int = 6) -> None:
    """Write an image atomically (temp file + rename).

    By default every image is written RGB. With ``keep_gray`` an (H,W) or (H,W,1) image is written
    as an 8-bit gray PNG and an (H,W,3) one as RGB; other shapes are an error. ``compress_level``
    (0-9) trades file size for speed (1 for per-frame captures).
    """
    from PIL import Image

    arr = to_uint8(img, rgb=not keep_gray)
    if keep_gray:
        if arr.ndim == 3 and arr.shape[-1] == 1:
            arr = arr[..., 0]
        if arr.ndim not in (2, 3) or (arr.ndim == 3 and arr.shape[-1] != 3):
            raise ValueError(f"save_png {path}: expected (H,W,3) or (H,W[,1]) image, got {arr.shape}")
    with atomic_path(path, suffix=".png") as tmp:
        Image.fromarray(arr).save(tmp, format="PNG", compress_level=compress_level)
