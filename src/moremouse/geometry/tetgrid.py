"""Conforming tetrahedral grid of a cube (Kuhn / Freudenthal split), cached in the user cache.

The cube [-bound, bound]³ is cut into ``resolution`` cells per axis; lattice vertex (i, j, k) sits
at ``-bound + 2·bound·(i, j, k) / resolution`` and has flat index ``(i·(R+1) + j)·(R+1) + k``.
Every cell is split into the 6 tetrahedra of the Kuhn split: for each permutation (a, b, c) of the
axes, the tet walks from the cell's low corner along e_a, then e_b, then e_c to the high corner.
All cells are split along the same main diagonal (1, 1, 1), so neighbouring cells cut their shared
square along the same face diagonal: the grid is conforming (every interior triangle is shared by
exactly two tets). Every tet is stored with positive orientation (signed volume > 0, i.e.
``det(v1 - v0, v2 - v0, v3 - v0) > 0``). Each lattice vertex v is joined by grid edges exactly to
v + d for the 7 nonzero d in {0, 1}³ (see :func:`grid_edges`).

Memory: ``(R+1)³`` vertices and ``6·R³`` tets. The int64 tet tensor alone takes 192·R³ bytes:
0.4 GB at R = 128, 1.4 GB at 192, 3.2 GB at 256. Measured peak RSS of building: 1.6 GB at 128
(~1 s), 5.7 GB at 256 (~22 s on a loaded 2-core box; the cache file is then 1.8 GB, 0.23 GB at
128). So 256 works where several GB are free, but every per-tet temporary of a consumer adds to
that and a training step at 256 is slow; R ≤ 128 is the practical limit (DMTet trains at 64–128).

Cache: the unit grid (bound 1) is stored per resolution as ``tetgrid_v1_r{R}.npz`` (float32
``verts``, int32 ``tets``) under :func:`moremouse.utils.paths.cache_dir` ``("tetgrid")``, written
atomically and read with ``allow_pickle=False``; an unreadable or inconsistent file is rebuilt.
"""

from __future__ import annotations

import itertools
import zipfile
from pathlib import Path
from typing import Optional, Tuple

import numpy as np
import torch
from torch import Tensor

from ..utils.paths import atomic_path, cache_dir

CACHE_VERSION = 1

#: The 7 grid-edge directions: every nonzero vector of {0, 1}³ (axis, face diagonals, main diagonal).
EDGE_DIRECTIONS = np.array([d for d in itertools.product((0, 1), repeat=3) if any(d)], dtype=np.int64)


def _kuhn_offsets() -> np.ndarray:
    """(6, 4, 3) int corner offsets of the 6 Kuhn tets of a unit cell, each positively oriented."""
    eye = np.eye(3, dtype=np.int64)
    tets = []
    for perm in itertools.permutations(range(3)):
        path = [np.zeros(3, np.int64)]
        for axis in perm:
            path.append(path[-1] + eye[axis])
        t = np.stack(path)
        if np.linalg.det((t[1:] - t[0]).astype(np.float64)) < 0:
            t = t[[0, 2, 1, 3]]  # odd permutation: swapping two corners flips the orientation
        tets.append(t)
    return np.stack(tets)


def _unit_verts(resolution: int) -> np.ndarray:
    """(N, 3) float64 lattice coordinates of the unit grid, N = (R+1)³, flat order (i, j, k)."""
    lin = np.linspace(-1.0, 1.0, resolution + 1)
    g = np.meshgrid(lin, lin, lin, indexing="ij")
    return np.stack([a.reshape(-1) for a in g], 1)


def _build_tets(resolution: int) -> np.ndarray:
    """(6·R³, 4) int32 tets of the unit grid (cell-major: the 6 tets of a cell are consecutive)."""
    r, n1 = resolution, resolution + 1
    strides = np.array([n1 * n1, n1, 1], dtype=np.int64)
    off = (_kuhn_offsets() @ strides).astype(np.int32)  # (6, 4) flat offsets from the low corner
    idx = np.arange(r, dtype=np.int32)
    base = (idx[:, None, None] * np.int32(n1 * n1) + idx[None, :, None] * np.int32(n1)
            + idx[None, None, :]).reshape(-1)  # (R³,) flat low corners
    return (base[:, None, None] + off[None]).reshape(-1, 4)


def _cache_file(resolution: int) -> Path:
    return cache_dir("tetgrid") / f"tetgrid_v{CACHE_VERSION}_r{resolution}.npz"


def _load_cached(path: Path, resolution: int) -> Optional[Tuple[np.ndarray, np.ndarray]]:
    """The cached (verts, tets) if the file is readable and consistent, else None."""
    n, t = (resolution + 1) ** 3, 6 * resolution ** 3
    try:
        with np.load(path, allow_pickle=False) as z:
            verts, tets = z["verts"], z["tets"]
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile):
        return None
    if verts.shape != (n, 3) or tets.shape != (t, 4) or verts.dtype != np.float32 or tets.dtype != np.int32:
        return None
    if t and (tets.min() < 0 or tets.max() >= n or not np.all(np.abs(verts) <= 1.0)):
        return None
    return verts, tets


def unit_tet_grid(resolution: int, use_cache: bool = True) -> Tuple[np.ndarray, np.ndarray]:
    """The unit grid ([-1, 1]³) as numpy: verts (N, 3) float32, tets (T, 4) int32; cached on disk."""
    if int(resolution) != resolution or resolution < 1:
        raise ValueError(f"tet grid resolution must be a positive integer, got {resolution!r}")
    resolution = int(resolution)
    path = _cache_file(resolution) if use_cache else None
    if path is not None and path.exists():
        hit = _load_cached(path, resolution)
        if hit is not None:
            return hit
    verts = _unit_verts(resolution).astype(np.float32)
    tets = _build_tets(resolution)
    if path is not None:
        with atomic_path(path, suffix=".npz") as tmp:
            with open(tmp, "wb") as f:
                np.savez(f, verts=verts, tets=tets)
    return verts, tets


def tet_grid(resolution: int, bound: float = 1.0, device=None, dtype: torch.dtype = torch.float32,
             use_cache: bool = True) -> Tuple[Tensor, Tensor]:
    """Conforming Kuhn tet grid of [-bound, bound]³ with ``resolution`` cells per axis.

    Returns:
        verts: (N, 3) ``dtype`` lattice points, N = (resolution + 1)³.
        tets: (T, 4) long vertex indices, T = 6·resolution³, each tet positively oriented.
    Float32 vertices come from the cache; other dtypes are recomputed exactly in float64 first.
    """
    verts_np, tets_np = unit_tet_grid(resolution, use_cache)
    if dtype == torch.float32:
        verts = torch.from_numpy(verts_np)
    else:
        verts = torch.from_numpy(_unit_verts(int(resolution))).to(dtype)
    verts = (verts * bound).to(device=device)
    tets = torch.from_numpy(tets_np).to(device=device, dtype=torch.long)
    return verts, tets


def grid_edges(resolution: int, device=None) -> Tensor:
    """(E, 2) long unique edges of :func:`tet_grid` (each pair ``(v, v + d)``, first index smaller),
    built analytically from the 7 edge directions, E = Σ_d Π_axis (R + 1 − d_axis); rows are grouped
    by direction (not sorted; :func:`tet_edges` gives the same set sorted)."""
    n1 = int(resolution) + 1
    strides = np.array([n1 * n1, n1, 1], dtype=np.int64)
    out = []
    for d in EDGE_DIRECTIONS:
        axes = [np.arange(n1 - d[a], dtype=np.int64) for a in range(3)]
        start = (axes[0][:, None, None] * strides[0] + axes[1][None, :, None] * strides[1]
                 + axes[2][None, None, :]).reshape(-1)
        out.append(np.stack([start, start + int(d @ strides)], 1))
    return torch.from_numpy(np.concatenate(out)).to(device)


def tet_edges(tets: Tensor, num_verts: int) -> Tensor:
    """(E, 2) long unique undirected edges (smaller index first) of any tet mesh ``tets`` (T, 4)."""
    pairs = tets[:, [[0, 1], [0, 2], [0, 3], [1, 2], [1, 3], [2, 3]]].reshape(-1, 2)
    lo, hi = pairs.amin(1), pairs.amax(1)
    key = torch.unique(lo * int(num_verts) + hi)
    return torch.stack([key // int(num_verts), key % int(num_verts)], 1)


def tet_volumes(verts: Tensor, tets: Tensor) -> Tensor:
    """Signed volumes (T,) of tets (T, 4) over verts (N, 3): det(v1 - v0, v2 - v0, v3 - v0) / 6."""
    v = verts[tets]  # (T, 4, 3)
    e1, e2, e3 = v[:, 1] - v[:, 0], v[:, 2] - v[:, 0], v[:, 3] - v[:, 0]
    return (e1 * torch.cross(e2, e3, dim=-1)).sum(-1) / 6.0
