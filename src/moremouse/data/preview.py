"""Preview grid of dense-view scenes: one row per (scene, view), columns RGB | embedding | mask | depth."""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np

from ..utils.images import save_png
from .shards import ShardReader


def depth_to_gray(depth: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """(H,W,1) depth -> (H,W,3) in [0,1]: near = bright, background black (range over the mask)."""
    fg = mask[..., 0] > 0.5
    out = np.zeros(depth.shape[:2], np.float32)
    if fg.any():
        d = depth[..., 0][fg]
        lo, hi = float(d.min()), float(d.max())
        out[fg] = 1.0 - 0.8 * (depth[..., 0][fg] - lo) / max(hi - lo, 1e-6)
    return np.repeat(out[..., None], 3, -1)


def preview_rows(reader: ShardReader, scenes: Sequence[int], views: Sequence[int] = (0, 2)) -> np.ndarray:
    """(R*H, 4*W, 3) float grid for the given scenes (views clipped to what a scene has)."""
    rows = []
    for i in scenes:
        n = reader.scenes[i]["num_views"]
        vs = sorted({min(v, n - 1) for v in views})
        a = reader.views(i, vs, ["rgb", "embedding", "mask", "depth"])
        for k in range(len(vs)):
            m = a["mask"][k]
            rows.append(np.concatenate([a["rgb"][k], a["embedding"][k], np.repeat(m, 3, -1),
                                        depth_to_gray(a["depth"][k], m)], 1))
    if not rows:
        raise ValueError("preview: no scenes to show")
    return np.concatenate(rows, 0)


def write_preview(path: Path, reader: ShardReader, num_scenes: int = 4) -> Path:
    """Write the PNG grid of the first ``num_scenes`` scenes atomically."""
    n = min(int(num_scenes), len(reader))
    grid = preview_rows(reader, np.linspace(0, len(reader) - 1, n).round().astype(int).tolist())
    save_png(path, grid)
    return Path(path)
