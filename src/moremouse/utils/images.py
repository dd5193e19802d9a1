"""Image helpers shared by previews and validation grids: uint8 conversion, tiling, atomic PNG."""

from __future__ import annotations

import os
from typing import Sequence, Union

import numpy as np

from .paths import atomic_path

ArrayLike = Union[np.ndarray, "torch.Tensor"]  # noqa: F821


def to_uint8(img: ArrayLike) -> np.ndarray:
    """(H,W), (H,W,1) or (H,W,3) float in [0,1] (or uint8) -> (H,W,3) uint8."""
    if hasattr(img, "detach"):
        img = img.detach().float().cpu().numpy()
    img = np.asarray(img)
    if img.dtype != np.uint8:
        img = (np.clip(img, 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)
    if img.ndim == 2:
        img = img[..., None]
    if img.shape[-1] == 1:
        img = np.repeat(img, 3, axis=-1)
    return img[..., :3]


def tile_grid(rows: Sequence[Sequence[ArrayLike]], pad: int = 2, pad_value: int = 255) -> np.ndarray:
    """Rows of images -> one (H,W,3) uint8 grid; every tile is resized (nearest) to the first tile's size."""
    from PIL import Image

    tiles = [[to_uint8(x) for x in row] for row in rows if len(row)]
    if not tiles:
        raise ValueError("tile_grid: no images")
    th, tw = tiles[0][0].shape[:2]
    ncol = max(len(r) for r in tiles)
    grid = np.full((len(tiles) * (th + pad) + pad, ncol * (tw + pad) + pad, 3), pad_value, np.uint8)
    for i, row in enumerate(tiles):
        for j, t in enumerate(row):
            if t.shape[:2] != (th, tw):
                t = np.asarray(Image.fromarray(t).resize((tw, th), Image.NEAREST))
            y, x = pad + i * (th + pad), pad + j * (tw + pad)
            grid[y:y + th, x:x + tw] = t
    return grid


def save_png(path: os.PathLike, img: ArrayLike) -> None:
    """Write an image atomically (temp file + rename)."""
    from PIL import Image

    with atomic_path(path, suffix=".png") as tmp:
        Image.fromarray(to_uint8(img)).save(tmp, format="PNG")
