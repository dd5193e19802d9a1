"""Contact sheet of a capture: a few frames (rows) x all cameras (columns), downscaled."""

from __future__ import annotations

import os
from typing import Optional

import numpy as np
from PIL import Image

from .layout import write_png
from .loader import CaptureSequence


def contact_sheet(seq: CaptureSequence, num_frames: int = 4, tile_width: int = 160, pad: int = 2) -> np.ndarray:
    """(rows*th + pad, C*tile_width + pad, 3) uint8 grid of evenly spaced complete frames.

    The mask outline is not drawn: the sheet shows exactly what the images hold.
    """
    if len(seq) == 0:
        raise ValueError(f"{seq.root}: no complete frames to preview")
    rows = np.unique(np.linspace(0, len(seq) - 1, min(num_frames, len(seq))).round().astype(int))
    W, H = seq.cameras.width, seq.cameras.height
    tw = min(tile_width, W)
    th = max(1, round(H * tw / W))
    C = seq.num_cameras
    sheet = np.full((len(rows) * (th + pad) + pad, C * (tw + pad) + pad, 3), 255, np.uint8)
    for r, i in enumerate(rows):
        imgs = (seq.frame(int(i))["images"].numpy() * 255 + 0.5).astype(np.uint8)
        for c in range(C):
            tile = np.asarray(Image.fromarray(imgs[c]).resize((tw, th), Image.BILINEAR))
            y, x = pad + r * (th + pad), pad + c * (tw + pad)
            sheet[y:y + th, x:x + tw] = tile
    return sheet


def write_preview(seq: CaptureSequence, path: Optional[os.PathLike] = None, **kw) -> str:
    """Write the contact sheet (default CAPTURE/preview.png) atomically; returns its path."""
    path = path or seq.layout.preview_png
    write_png(path, contact_sheet(seq, **kw))
    return str(path)
