"""Per-view image encodings of the dense-view shards (see docs/dataset_format.md).

rgb, embedding: uint8 RGB PNG; mask: uint8 greyscale PNG; normal: uint8 RGB PNG of
``(n + 1) / 2``; depth: float16 ``.npy``. Decoding gives float32 arrays (H,W,C).
"""

from __future__ import annotations

import io
from typing import Dict, Tuple

import numpy as np
from PIL import Image

from ..errors import InputError

#: field -> (file extension, channels)
FIELDS: Dict[str, Tuple[str, int]] = {
    "rgb": ("png", 3),
    "mask": ("png", 1),
    "embedding": ("png", 3),
    "normal": ("png", 3),
    "depth": ("npy", 1),
}


def _check(field: str, arr: np.ndarray) -> np.ndarray:
    if field not in FIELDS:
        raise ValueError(f"unknown dense-view field {field!r}; known: {', '.join(FIELDS)}")
    arr = np.asarray(arr)
    if arr.ndim == 2:
        arr = arr[..., None]
    if arr.ndim != 3 or arr.shape[-1] != FIELDS[field][1]:
        raise ValueError(f"field {field!r} must be (H,W,{FIELDS[field][1]}), got {arr.shape}")
    return arr


def _to_uint8(x: np.ndarray) -> np.ndarray:
    return np.clip(np.rint(np.asarray(x, dtype=np.float32) * 255.0), 0, 255).astype(np.uint8)


def encode(field: str, arr: np.ndarray, compress_level: int = 1) -> bytes:
    """One view (H,W,C) float -> member bytes. PNG level 1: big speed win, ~10% larger files."""
    arr = _check(field, arr)
    ext = FIELDS[field][0]
    buf = io.BytesIO()
    if ext == "npy":
        np.save(buf, arr.astype(np.float16), allow_pickle=False)
        return buf.getvalue()
    if field == "normal":
        arr = (np.asarray(arr, dtype=np.float32) + 1.0) * 0.5
    u8 = arr if arr.dtype == np.uint8 else _to_uint8(arr)
    img = Image.fromarray(u8[..., 0], mode="L") if u8.shape[-1] == 1 else Image.fromarray(u8, mode="RGB")
    img.save(buf, format="PNG", compress_level=compress_level)
    return buf.getvalue()


def decode(field: str, data: bytes, source: str = "dense-view member") -> np.ndarray:
    """Member bytes -> (H,W,C) float32 (rgb/mask/embedding in [0,1], normal in [-1,1]).

    Corrupt bytes raise one :class:`~moremouse.errors.InputError` line naming ``source``."""
    if field not in FIELDS:
        raise ValueError(f"unknown dense-view field {field!r}; known: {', '.join(FIELDS)}")
    try:
        if FIELDS[field][0] == "npy":
            arr = np.load(io.BytesIO(data), allow_pickle=False).astype(np.float32)
            return arr if arr.ndim == 3 else arr[..., None]
        with Image.open(io.BytesIO(data)) as im:
            arr = np.asarray(im, dtype=np.float32) / 255.0
    except (OSError, ValueError, EOFError, SyntaxError) as exc:  # PIL / numpy decoder errors
        from ..utils.images import decoder_error

        raise InputError(f"{source}: corrupt {field} data ({decoder_error(exc)}); "
                         "re-render this shard with moremouse-render") from exc
    if arr.ndim == 2:
        arr = arr[..., None]
    if field == "normal":
        arr = arr * 2.0 - 1.0
    return arr


def member_name(scene_key: str, view: int, field: str) -> str:
    """WebDataset-style name: everything before the first dot is the sample (scene) key."""
    return f"{scene_key}.{view:03d}.{field}.{FIELDS[field][0]}"
