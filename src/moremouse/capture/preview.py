"""Contact sheet of a capture: a few frames (rows) x all cameras (columns), downscaled."""

from __future__ import annotations

import os
from typing import Optional

import numpy as np

from ..errors import InputError
from ..utils.images import tile_grid
from .layout import write_png
from .loader import CaptureSequence


def contact_sheet(seq: CaptureSequence, num_frames: int = 4, tile_width: int = 160, pad: int = 2) -> np.ndarray:
    """(rows*th + pad, C*tile_width + pad, 3) uint8 grid of evenly spaced complete frames.

    The mask outline is not drawn: the sheet shows exactly what the images hold.
    """
    if len(seq) == 0:
        raise InputError(f"{seq.root}: no complete frames to preview")
    rows = np.unique(np.linspace(0, len(seq) - 1, min(num_frames, len(seq))).round().astype(int))
    W, H = seq.cameras.width, seq.cameras.height
    tw = min(tile_width, W)
    th = max(1, round(H * tw / W))
    frames = [list(seq.frame(int(i))["images"]) for i in rows]  # each (C,H,W,3) -> C tiles
    return tile_grid(frames, pad=pad, size=(th, tw), resample="bilinear")


def write_preview(seq: CaptureSequence, path: Optional[os.PathLike] = None, **kw) -> str:
    """Write the contact sheet (default CAPTURE/preview.png) atomically; returns its path."""
    path = path or seq.layout.preview_png
    write_png(path, contact_sheet(seq, **kw))
    return str(path)
