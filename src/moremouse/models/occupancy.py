"""Per-scene occupancy grids for empty-space skipping in the NeRF renderer (not in the paper).

A feed-forward reconstructor's density depends on its input (with ``lift: pixel_aligned`` even
the field itself does), so an occupancy grid belongs to one scene, i.e. to one render call: it
is built from the current network's density at the start of every call and thrown away after.
It therefore never goes stale during training and needs no refresh schedule; a grid pooled over
recent training scenes would bound only those scenes, not an unseen input, and could drop its
surface.

The grid splits the cube [-radius, radius]³ into G³ cells. The density is queried at the
(G+1)³ cell corners; a cell is occupied when any of its corners has σ > ``threshold``, or when it
lies within ``dilate`` cells of a cell with a corner above ``dilate_threshold`` (a margin around
surfaces, so a surface whose density rises between two corners is kept, without also widening
the faint fog a trained field leaves in empty space). Skipping a sample whose σ is below
``threshold`` drops at most ``threshold``·δ of optical depth, so at most ``threshold``·2·radius
along a whole ray; density finer than the grid is bounded only through the corners.

Resolution: the renderer's default is one cell per triplane texel (G = 64 for 64² planes), the
scale at which the features vary. Measured on the trained tiny (pixel-aligned) model over its 48
held-out scenes, 3 views each at 32 samples per ray: at G = 64 three of 7.1 M samples with
σ > 0.1 fell in empty cells (σ ≤ 0.21, at most 0.014 of optical depth dropped along a ray); at
G = 32 it was 551 samples, σ up to 1.05 and 0.057 of optical depth.
"""

from __future__ import annotations

from typing import Callable, Optional

import torch
from torch import Tensor, nn

from .field import NO_GRAD_BLOCK

#: corner points queried per field call while building a grid (cache-sized, as the field's own blocks)
BUILD_BLOCK = NO_GRAD_BLOCK


def grid_corners(resolution: int, radius: float, device=None, dtype=torch.float32) -> Tensor:
    """((G+1)³, 3) corner points of a G³ grid over [-radius, radius]³, x slowest (index i·(G+1)²+j·(G+1)+k)."""
    c = torch.linspace(-radius, radius, resolution + 1, device=device, dtype=dtype)
    return torch.stack(torch.meshgrid(c, c, c, indexing="ij"), -1).reshape(-1, 3)


@torch.no_grad()
def build_occupancy(field: nn.Module, triplanes: Tensor, radius: float, resolution: int, threshold: float,
                    activation: Callable[[Tensor], Tensor], density_bias: float, dilate: int = 1,
                    dilate_threshold: Optional[float] = None) -> Tensor:
    """Occupancy of each batch element's density field.

    Args:
        field: ``field(triplanes, points (B,N,3), heads=["density"])`` (raw density, as the renderer reads it).
        triplanes: (B, 3, C, H, W).
        activation, density_bias: the renderer's σ = activation(raw + bias).
        threshold, dilate, dilate_threshold: see the module doc (``dilate_threshold`` None = ``threshold``).
    Returns:
        (B, G, G, G) bool, indexed [b, ix, iy, iz] along x, y, z.
    """
    b, g = triplanes.shape[0], int(resolution)
    dtype = torch.promote_types(triplanes.dtype, torch.float32)
    pts = grid_corners(g, radius, triplanes.device, dtype).unsqueeze(0).expand(b, -1, -1)
    raw = torch.cat([field(triplanes, pts[:, i:i + BUILD_BLOCK].contiguous(), heads=["density"])["density"]
                     for i in range(0, pts.shape[1], BUILD_BLOCK)], 1)
    sigma = activation(raw.float() + density_bias).view(b, g + 1, g + 1, g + 1)
    cells = sigma
    for dim in (1, 2, 3):  # max over each cell's 8 corners, one axis at a time -> (B, G, G, G)
        cells = torch.maximum(cells.narrow(dim, 0, g), cells.narrow(dim, 1, g))
    occ = cells > threshold
    if dilate > 0:
        occ = occ | _dilate(cells > (threshold if dilate_threshold is None else dilate_threshold), dilate)
    return occ


def _dilate(mask: Tensor, k: int) -> Tensor:
    """(B, G, G, G) bool grown by k cells along each axis in turn (a (2k+1)³ box)."""
    for dim in (1, 2, 3):
        grown = mask.clone()
        for shift in range(1, k + 1):
            n = mask.shape[dim] - shift
            if n <= 0:
                break
            grown.narrow(dim, shift, n).logical_or_(mask.narrow(dim, 0, n))
            grown.narrow(dim, 0, n).logical_or_(mask.narrow(dim, shift, n))
        mask = grown
    return mask


def lookup_occupancy(grid: Tensor, points: Tensor, radius: float) -> Tensor:
    """grid (B, G, G, G) bool, points (B, ..., 3) -> (B, ...) bool: the cell holding each point.
    Points outside the cube read the nearest border cell (the renderer looks up only samples
    inside its sphere, which the cube holds)."""
    g = grid.shape[1]
    return lookup_cells(grid, (points + radius) * (g / (2 * radius)))


def lookup_cells(grid: Tensor, cells: Tensor) -> Tensor:
    """grid (B, G, G, G) bool, cells (B, ..., 3) continuous cell coordinates (a point's
    (p + radius)·G / (2·radius); overwritten) -> (B, ...) bool, clamped to the grid."""
    b, g = grid.shape[0], grid.shape[1]
    cell = cells.clamp_(0, g - 1).floor_()
    strides = torch.tensor([g * g, g, 1], dtype=cell.dtype, device=cell.device)
    index = (cell.reshape(b, -1, 3) @ strides).long()  # exact: G³ is far below float's 2^24
    return torch.gather(grid.reshape(b, -1), 1, index).view(cells.shape[:-1])


def occupied_fraction(grid: Tensor) -> float:
    """Share of occupied cells (for logs and benchmarks)."""
    return float(grid.float().mean())
