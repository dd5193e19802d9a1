"""Isosurface extraction from a scalar field (stage-1 NeRF density) on a regular lattice.

The fine lattice has ``resolution`` samples per axis at ``linspace(-bound, bound, resolution)``
(axis order x, y, z = volume index order i, j, k). The dense path queries all of them (what
TripoSR does before marching cubes). The coarse-to-fine path:

1. queries a ``coarse``³ lattice over the same cube;
2. marks the coarse cells whose 8 corners are not all on one side of ``level`` (inside is
   ``value > level`` for ``inside="greater"``, ``value < level`` for ``"less"``), then dilates that
   mask by ``dilate`` cells (26-neighbourhood), so a surface piece that slips between coarse
   samples next to a detected one (thin parts) is still refined, and so every fine cell that
   touches a detected coarse cell has all its corners truly evaluated;
3. queries the fine samples that fall in marked cells and fills every other fine sample with the
   trilinear upsampling of the coarse values: inside an unmarked cell all corners are on one side,
   so the convex combination stays on that side and no spurious surface appears there;
4. runs ``skimage.measure.marching_cubes`` on the fine volume (restricted to the marked region).

A feature that no coarse sample lands in, and that touches no coarse cell with a detected crossing,
is lost: the coarse spacing ``h = 2·bound/(coarse-1)`` is the detail scale it guarantees. Measured
on tilted thin capped cylinders (tests): radius ≥ 0.47 h came out identical to the dense mesh with
``dilate=1`` (and lost pieces with ``dilate=0``); radius 0.39 h lost pieces even with dilation, and
an axis-parallel one of that radius vanished. ``margin`` (a second, lower detection threshold)
recovers such parts when the field rises towards ``level`` near them (densities do); for a mouse
tail (diameter ~0.02 in a 0.87 cube) use ``coarse`` ≥ 96 or a margin.
Faces are wound counter-clockwise seen from outside (right-handed normals point out).
"""

from __future__ import annotations

import time
from typing import Callable, Dict, Optional, Tuple

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor

Query = Callable[[Tensor], Tensor]


def _lattice_points(flat: Tensor, n: int, bound: float) -> Tensor:
    """(P, 3) float32 positions of flat indices ``flat`` (P,) of an n³ lattice over [-bound, bound]³."""
    i, rem = flat // (n * n), flat % (n * n)
    ijk = torch.stack([i, rem // n, rem % n], 1).to(torch.float64)
    return (ijk * (2.0 * bound / (n - 1)) - bound).to(torch.float32)


def _run_query(query: Query, flat: Tensor, n: int, bound: float, chunk: int, device) -> Tensor:
    """Values (P,) float32 on CPU of ``query`` at the lattice points ``flat`` (P,), in chunks, no grad."""
    out = torch.empty(flat.shape[0], dtype=torch.float32)
    with torch.no_grad():
        for s in range(0, flat.shape[0], chunk):
            pts = _lattice_points(flat[s:s + chunk], n, bound).to(device)
            val = query(pts)
            if val.numel() != pts.shape[0]:
                raise ValueError(f"query must return one value per point: got {tuple(val.shape)} "
                                 f"for {pts.shape[0]} points")
            out[s:s + chunk] = val.reshape(-1).float().cpu()
    return out


def _marked_cells(vals: Tensor, level: float, dilate: int, margin: float = 0.0) -> Tensor:
    """Coarse values (C, C, C), inside = vals > level -> (C-1)³ bool cells, dilated: those with
    some corner above ``level - margin`` and not all corners above ``level``."""
    near = (vals > level - margin).float()[None, None]  # (1, 1, C, C, C)
    occ = (vals > level).float()[None, None]
    hi = F.max_pool3d(near, 2, stride=1)  # some corner inside (or within the margin)
    lo = -F.max_pool3d(-occ, 2, stride=1)  # all corners inside
    cells = (hi > lo).float()
    if dilate > 0:
        cells = F.max_pool3d(cells, 2 * dilate + 1, stride=1, padding=dilate)
    return cells[0, 0] > 0


def _fine_mask(cells: Tensor, resolution: int) -> Tensor:
    """(R, R, R) bool: fine samples lying in a marked coarse cell (cells (C-1)³ bool)."""
    nc = cells.shape[0]
    idx = torch.arange(resolution, dtype=torch.float64) * nc / (resolution - 1)
    cell = idx.floor().long().clamp(0, nc - 1)  # (R,) coarse cell of each fine index per axis
    return cells[cell[:, None, None], cell[None, :, None], cell[None, None, :]]


def _marching_cubes(vol: np.ndarray, level: float, bound: float, mask: Optional[np.ndarray]):
    """Volume (R, R, R) float32, inside = vol > level -> verts (M, 3) float32 world, faces (F, 3) int64."""
    from skimage.measure import marching_cubes

    r = vol.shape[0]
    h = 2.0 * bound / (r - 1)
    verts, faces, _, _ = marching_cubes(vol, level, spacing=(h, h, h), mask=mask)
    verts = (verts - bound).astype(np.float32)
    # skimage's default gradient_direction="descent" winds faces clockwise seen from the side with
    # the larger values; reverse them so right-handed normals point out of the value > level region.
    return verts, np.ascontiguousarray(faces[:, ::-1]).astype(np.int64)


def _coarse_to_fine(query: Query, resolution: int, coarse: int, sign: float, level: float, bound: float,
                    chunk: int, device, dilate: int, margin: float, stats: Dict):
    """Fine volume (R, R, R) float32 (sign-adjusted, inside = > level) and the refined fine mask."""
    cvals = sign * _run_query(query, torch.arange(coarse ** 3), coarse, bound, chunk, device)
    cvals = cvals.view(coarse, coarse, coarse)
    cells = _marked_cells(cvals, level, dilate, margin)
    fine = _fine_mask(cells, resolution)
    flat = fine.reshape(-1).nonzero().squeeze(1)
    vol = F.interpolate(cvals[None, None], size=(resolution,) * 3, mode="trilinear", align_corners=True)[0, 0]
    vol.view(-1)[flat] = sign * _run_query(query, flat, resolution, bound, chunk, device)
    stats.update(coarse_points=coarse ** 3, fine_points=int(flat.numel()),
                 marked_cell_fraction=float(cells.float().mean()))
    return vol, fine


def extract_isosurface(query: Query, resolution: int = 256, *, level: float, bound: float,
                       coarse: Optional[int] = 64, chunk: int = 262144, inside: str = "greater",
                       dilate: int = 1, margin: float = 0.0, device=None) -> Tuple[np.ndarray, np.ndarray, Dict]:
    """Mesh of the ``level`` set of ``query`` over [-bound, bound]³ on a ``resolution``³ lattice.

    Args:
        query: maps points (N, 3) float32 on ``device`` to values (N,) (or (N, 1)); called under
            ``torch.no_grad()`` on at most ``chunk`` points at a time.
        resolution: fine samples per axis (≥ 2). coarse: coarse samples per axis for the
            coarse-to-fine pass; ``None`` (or ≥ resolution) = dense, every fine sample queried.
        inside: ``"greater"`` (density: inside is value > level) or ``"less"`` (inside < level).
        dilate: coarse cells added around each detected one (≥ 1 recommended).
        margin: value slack of the coarse test (≥ 0, in field units): a cell also counts when a
            corner is above ``level - margin`` (after the ``inside`` sign flip), so a thin part
            whose peak slips between the coarse samples but raises them near ``level`` survives.
    Returns:
        verts (M, 3) float32 world units, faces (F, 3) int64 (outward winding), stats with
        ``points_queried``, ``dense_points``, ``fraction`` (queried / dense), ``query_seconds``,
        ``mc_seconds``, ``empty`` (True when no surface was found; ``reason`` says why).
    """
    if inside not in ("greater", "less"):
        raise ValueError(f"inside must be 'greater' or 'less', got {inside!r}")
    if resolution < 2 or (coarse is not None and coarse < 2) or dilate < 0 or margin < 0:
        raise ValueError(f"need resolution >= 2, coarse >= 2 or None, dilate >= 0, margin >= 0; "
                         f"got {resolution}, {coarse}, {dilate}, {margin}")
    sign = 1.0 if inside == "greater" else -1.0
    lvl = sign * float(level)
    device = torch.device(device or "cpu")
    dense = coarse is None or coarse >= resolution
    stats: Dict = dict(resolution=resolution, coarse=None if dense else coarse, dense_points=resolution ** 3,
                       empty=False, reason=None)
    t0 = time.perf_counter()
    if dense:
        vol = sign * _run_query(query, torch.arange(resolution ** 3), resolution, bound, chunk, device)
        vol, mask = vol.view((resolution,) * 3), None
        stats.update(coarse_points=0, fine_points=resolution ** 3, marked_cell_fraction=1.0)
    else:
        vol, mask = _coarse_to_fine(query, resolution, coarse, sign, lvl, bound, chunk, device, dilate,
                                    float(margin), stats)
    stats["query_seconds"] = time.perf_counter() - t0
    stats["points_queried"] = stats["coarse_points"] + stats["fine_points"]
    stats["fraction"] = stats["points_queried"] / stats["dense_points"]
    t1 = time.perf_counter()
    above = vol > lvl
    n_in = int(above.sum())
    if n_in == 0 or n_in == vol.numel():
        where = "at every sample" if dense else "at every coarse sample and refined sample"
        stats.update(empty=True, reason=f"field is {'outside' if n_in == 0 else 'inside'} {where}",
                     mc_seconds=0.0, verts=0, faces=0)
        return np.zeros((0, 3), np.float32), np.zeros((0, 3), np.int64), stats
    verts, faces = _marching_cubes(vol.numpy(), lvl, bound, None if mask is None else mask.numpy())
    stats.update(mc_seconds=time.perf_counter() - t1, verts=len(verts), faces=len(faces))
    if len(faces) == 0:
        stats.update(empty=True, reason="no level crossing in the refined region")
    return verts, faces, stats


def chamfer_distance(a: np.ndarray, b: np.ndarray) -> Tuple[float, float]:
    """Symmetric point-set distances between a (P, 3) and b (Q, 3) (e.g. two meshes' vertices):
    (chamfer = mean of the two mean nearest-neighbour distances, Hausdorff = the largest one)."""
    from scipy.spatial import cKDTree

    if len(a) == 0 or len(b) == 0:
        return (0.0, 0.0) if len(a) == len(b) else (float("inf"), float("inf"))
    d_ab = cKDTree(b).query(a)[0]
    d_ba = cKDTree(a).query(b)[0]
    return 0.5 * (float(d_ab.mean()) + float(d_ba.mean())), float(max(d_ab.max(), d_ba.max()))
