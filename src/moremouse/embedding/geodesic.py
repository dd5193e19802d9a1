"""All-pairs geodesic distances G_V (V,V) on a triangle mesh, float32, filled in row blocks.

Methods (per connected component; components are joined by Euclidean bridges, see ``mesh.py``):

* ``"heat"`` (default): the heat method of Crane et al. via potpourri3d
  (``MeshHeatMethodDistanceSolver``, intrinsic-Delaunay "robust" Laplacian, one prefactored
  solve per source). Mean relative error vs great circles: 1.7 % on a 642-vertex icosphere,
  1.0 % on 2562 vertices (it converges with resolution).
* ``"dijkstra"``: shortest paths along mesh edges (scipy.sparse.csgraph). Exact on the edge
  graph but overestimates surface geodesics (zig-zag paths: 6.5-6.7 % on both icospheres above);
  about 3x faster.

The heat method is not exactly symmetric, so G is averaged with its transpose in place.
"""

from __future__ import annotations

import logging
import time
from typing import Callable, List, Optional, Sequence

import numpy as np

from ..errors import ConfigError
from .mesh import Component, as_mesh_arrays, split_components

log = logging.getLogger(__name__)

METHODS = ("heat", "dijkstra")


class _RowSolver:
    """Distances from chosen sources to every vertex of one component: rows(idx) -> (len(idx), n)."""

    def __init__(self, verts: np.ndarray, faces: np.ndarray, method: str, t_coef: float):
        self.n = len(verts)
        self.method = method
        if self.n == 1 or len(faces) == 0:
            self.kind = "point"
        elif method == "heat":
            import potpourri3d as pp3d

            self.kind = "heat"
            self.solver = pp3d.MeshHeatMethodDistanceSolver(verts, faces, t_coef=t_coef, use_robust=True)
        else:
            import scipy.sparse as sp  # scipy imports lazily: registry load stays fast

            self.kind = "dijkstra"
            e = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
            w = np.linalg.norm(verts[e[:, 0]] - verts[e[:, 1]], axis=1)
            g = sp.coo_matrix((w, (e[:, 0], e[:, 1])), shape=(self.n, self.n)).tocsr()
            self.graph = g.maximum(g.T)

    def rows(self, idx: np.ndarray) -> np.ndarray:
        if self.kind == "point":
            return np.zeros((len(idx), self.n))
        if self.kind == "heat":
            return np.stack([self.solver.compute_distance(int(i)) for i in idx])
        from scipy.sparse import csgraph

        return csgraph.dijkstra(self.graph, directed=False, indices=idx)


def symmetrize_(G: np.ndarray, block: int = 2048) -> np.ndarray:
    """In place G <- (G + G^T) / 2, block by block (no full-size temporary)."""
    n = len(G)
    for i0 in range(0, n, block):
        i1 = min(i0 + block, n)
        for j0 in range(i0, n, block):
            j1 = min(j0 + block, n)
            m = 0.5 * (G[i0:i1, j0:j1] + G[j0:j1, i0:i1].T)
            G[i0:i1, j0:j1] = m
            G[j0:j1, i0:i1] = m.T
    return G


def _put(G: np.ndarray, rows: np.ndarray, cols: np.ndarray, values: np.ndarray) -> None:
    """G[rows][:, cols] = values, with a slice fast path for contiguous index ranges."""
    def as_slice(ix):
        if len(ix) and ix[-1] - ix[0] + 1 == len(ix) and np.all(np.diff(ix) == 1):
            return slice(int(ix[0]), int(ix[-1]) + 1)
        return None

    rs, cs = as_slice(rows), as_slice(cols)
    if rs is not None and cs is not None:
        G[rs, cs] = values
    else:
        G[np.ix_(rows, cols)] = values


def geodesic_matrix(
    vertices,
    faces,
    method: str = "heat",
    t_coef: float = 1.0,
    block: int = 512,
    components: Optional[List[Component]] = None,
    progress: Optional[Callable[[int, int], None]] = None,
) -> np.ndarray:
    """All-pairs geodesic distances.

    Args:
        vertices: (V,3) mesh vertices; faces: (F,3) triangles.
        method: "heat" or "dijkstra" (see module docstring).
        t_coef: heat-method time step factor (t = t_coef · h², h = mean edge length).
        block: rows solved between progress reports.
        components: precomputed :func:`split_components` output (else computed here).
        progress: optional callback(done_rows, total_rows).

    Returns:
        G: (V,V) float32, symmetric, zero diagonal, finite (components joined by bridges).
    """
    if method not in METHODS:
        raise ConfigError(f"unknown geodesic method {method!r}; choose one of {', '.join(METHODS)}")
    v, f = as_mesh_arrays(vertices, faces)
    comps = components if components is not None else split_components(v, f)
    n = len(v)
    G = np.empty((n, n), dtype=np.float32)  # np.empty: every entry is written below
    hub = comps[0]
    t0 = time.perf_counter()
    solver = _RowSolver(v[hub.vertices], hub.faces, method, t_coef)
    for r0 in range(0, len(hub.vertices), block):
        r = np.arange(r0, min(r0 + block, len(hub.vertices)))
        _put(G, hub.vertices[r], hub.vertices, solver.rows(r))
        if progress is not None:
            progress(int(r[-1]) + 1, n)
    log.debug("hub component (%d verts): %.2fs", len(hub.vertices), time.perf_counter() - t0)

    # Small components: own distances + bridge to the hub (d = d_c(i,b) + |b-a| + d_hub(a,j)).
    to_hub: List[np.ndarray] = []
    for comp in comps[1:]:
        D = _RowSolver(v[comp.vertices], comp.faces, method, t_coef).rows(np.arange(len(comp.vertices)))
        D = 0.5 * (D + D.T)
        _put(G, comp.vertices, comp.vertices, D)
        a = comp.bridge_hub
        hub_row = 0.5 * (G[a, hub.vertices] + G[hub.vertices, a])
        th = D[:, comp.bridge_local] + comp.bridge_length
        _put(G, comp.vertices, hub.vertices, th[:, None] + hub_row[None, :])
        _put(G, hub.vertices, comp.vertices, th[None, :] + hub_row[:, None])
        to_hub.append(th)
    for p, (ca, ta) in enumerate(zip(comps[1:], to_hub)):
        for cb, tb in zip(comps[1 + p + 1:], to_hub[p + 1:]):
            ab = 0.5 * (G[ca.bridge_hub, cb.bridge_hub] + G[cb.bridge_hub, ca.bridge_hub])
            block_ab = ta[:, None] + ab + tb[None, :]
            _put(G, ca.vertices, cb.vertices, block_ab)
            _put(G, cb.vertices, ca.vertices, block_ab.T)
    if progress is not None:
        progress(n, n)
    symmetrize_(G)
    np.maximum(G, 0.0, out=G)  # the heat method can dip a hair below 0 next to the source
    np.fill_diagonal(G, 0.0)
    return G



def great_circle_distances(points: np.ndarray, radius: float, idx: Sequence[int]) -> np.ndarray:
    """Exact sphere geodesics r·acos(p̂·q̂) from points[idx] to all points: (len(idx), N)."""
    u = points / np.linalg.norm(points, axis=1, keepdims=True)
    return radius * np.arccos(np.clip(u[np.asarray(idx)] @ u.T, -1.0, 1.0))
