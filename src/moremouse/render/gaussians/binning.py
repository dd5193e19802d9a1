"""Tile binning: which Gaussians touch which 16×16 tile, depth-sorted, packed into padded chunks.

Everything here is index bookkeeping (no gradients); it is vectorised over cameras, Gaussians and
tiles with one sort, so the cost is O(intersections · log).
"""

from __future__ import annotations

from dataclasses import dataclass
import bisect
from typing import List

import torch
from torch import Tensor

#: A chunk holds tiles whose list lengths are within this ratio of its longest one.
PAD_RATIO = 0.7


@dataclass
class TileChunk:
    """A group of tiles rasterised together.

    tiles: (T,) flat tile ids (camera · tiles_per_image + ty · tiles_x + tx).
    gauss: (T,K) flat (camera · N + gaussian) ids in front-to-back order; padded slots hold 0.
    pad: (T,K) bool, True on padded slots.
    """

    tiles: Tensor
    gauss: Tensor
    pad: Tensor


@dataclass
class TileBins:
    tile_size: int
    tiles_x: int
    tiles_y: int
    chunks: List[TileChunk]
    num_intersections: int


def bin_gaussians(means2d: Tensor, radii: Tensor, depths: Tensor, width: int, height: int,
                  tile_size: int = 16, max_entries: int = 1 << 22) -> TileBins:
    """Bin projected Gaussians into tiles.

    Args:
        means2d: (B,N,2) pixels; radii: (B,N) integer radius (0 = culled); depths: (B,N).
        max_entries: bound on pixels · slots per chunk (memory of one compositing step is
            ~ max_entries × a few floats).
    """
    B, N = radii.shape
    dev = radii.device
    tx_n, ty_n = -(-width // tile_size), -(-height // tile_size)
    per_image = tx_n * ty_n
    with torch.no_grad():
        m = means2d.detach().double() / tile_size
        r = radii.double() / tile_size
        x0 = torch.floor(m[..., 0] - r).clamp(0, tx_n).long()
        x1 = torch.ceil(m[..., 0] + r).clamp(0, tx_n).long()
        y0 = torch.floor(m[..., 1] - r).clamp(0, ty_n).long()
        y1 = torch.ceil(m[..., 1] + r).clamp(0, ty_n).long()
        w, h = (x1 - x0), (y1 - y0)
        counts = torch.where(radii > 0, w * h, torch.zeros_like(w)).reshape(-1)
        total = int(counts.sum())
        if total == 0:
            return TileBins(tile_size, tx_n, ty_n, [], 0)
        flat = torch.repeat_interleave(torch.arange(B * N, device=dev), counts)  # (M,)
        start = torch.cumsum(counts, 0) - counts
        local = torch.arange(total, device=dev) - start[flat]  # position inside the rect
        wf, x0f, y0f = w.reshape(-1)[flat], x0.reshape(-1)[flat], y0.reshape(-1)[flat]
        tile = (flat // N) * per_image + (y0f + local // wf) * tx_n + (x0f + local % wf)
        # Depth order first, then a stable sort by tile keeps front-to-back order inside a tile.
        order = torch.argsort(depths.detach().reshape(-1)[flat], stable=True)
        tile, flat = tile[order], flat[order]
        order = torch.argsort(tile, stable=True)
        tile, flat = tile[order], flat[order]
        uniq, per_tile = torch.unique_consecutive(tile, return_counts=True)
        first = torch.cumsum(per_tile, 0) - per_tile
        chunks = _pack(uniq, per_tile, first, flat, tile_size * tile_size, max_entries)
    return TileBins(tile_size, tx_n, ty_n, chunks, total)


def _pack(uniq: Tensor, per_tile: Tensor, first: Tensor, flat: Tensor, pix: int, max_entries: int) -> List[TileChunk]:
    """Group tiles of similar list length (longest first) so that padding stays small."""
    order = torch.argsort(per_tile, descending=True)
    uniq, per_tile, first = uniq[order], per_tile[order], first[order]
    counts = per_tile.tolist()
    neg = [-c for c in counts]  # ascending, for bisect
    chunks: List[TileChunk] = []
    i, T = 0, len(counts)
    while i < T:
        k = counts[i]  # longest list in this chunk (sorted descending)
        n = max(1, min(T - i, max_entries // max(1, k * pix)))
        # Start a new chunk once lists get much shorter: bounds padding to ~1/PAD_RATIO.
        cut = bisect.bisect_left(neg, -PAD_RATIO * k, i)
        n = max(1, min(n, cut - i))
        sl = slice(i, i + n)
        slot = torch.arange(k, device=flat.device)
        idx = first[sl, None] + slot[None, :]
        pad = slot[None, :] >= per_tile[sl, None]
        gauss = torch.where(pad, torch.zeros_like(idx), flat[idx.clamp_max(flat.numel() - 1)])
        chunks.append(TileChunk(uniq[sl], gauss, pad))
        i += n
    return chunks
