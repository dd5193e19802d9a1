"""Skin of the procedural mouse: smooth union of round cones → marching cubes → Taubin smoothing,
then skinning weights (falloff from each bone's surface) and a cylindrical-chart UV atlas."""

from __future__ import annotations

import numpy as np


def segments(parents: np.ndarray, pos: np.ndarray, radii: np.ndarray):
    """Round-cone parts, one per non-root joint j: (a (S,3), b (S,3), ra (S,), rb (S,), driver (S,)).
    A part from parent p to j is driven (skinned) by the parent joint p."""
    child = np.nonzero(parents >= 0)[0]
    p = parents[child]
    return pos[p], pos[child], radii[p], radii[child], p


def part_distances(x: np.ndarray, a, b, ra, rb) -> np.ndarray:
    """Approximate signed distance (N,S) of points (N,3) to each round cone (radius lerped along the axis)."""
    ab = b - a  # (S,3)
    L2 = np.maximum((ab * ab).sum(-1), 1e-12)
    out = np.empty((len(x), len(a)), dtype=np.float64)
    for s in range(len(a)):  # loop over parts keeps memory at O(N)
        ap = x - a[s]
        h = np.clip(ap @ ab[s] / L2[s], 0.0, 1.0)
        d = np.linalg.norm(ap - h[:, None] * ab[s], axis=-1)
        out[:, s] = d - (ra[s] + (rb[s] - ra[s]) * h)
    return out


def smooth_min(d: np.ndarray, k: float) -> np.ndarray:
    """Polynomial smooth minimum over the last axis (N,S) -> (N,), blending radius k (mm)."""
    res = d[:, 0]
    for s in range(1, d.shape[1]):
        b = d[:, s]
        h = np.clip(0.5 + 0.5 * (b - res) / k, 0.0, 1.0)
        res = b * (1 - h) + res * h - k * h * (1 - h)
    return res


def skin_mesh(parents, pos, radii, voxel_mm: float = 1.0, blend_mm: float = 2.0, smooth_iters: int = 12):
    """Watertight skin surface. Returns vertices (V,3) mm and faces (F,3) with outward normals."""
    import trimesh
    from skimage.measure import marching_cubes

    a, b, ra, rb, _ = segments(parents, pos, radii)
    rmax = max(radii.max(), 1.0)
    lo = np.minimum(a, b).min(0) - rmax - 2 * voxel_mm
    hi = np.maximum(a, b).max(0) + rmax + 2 * voxel_mm
    axes = [np.arange(lo[i], hi[i] + voxel_mm, voxel_mm) for i in range(3)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    sdf = smooth_min(part_distances(grid, a, b, ra, rb), blend_mm).reshape([len(ax) for ax in axes])
    verts, faces, _, _ = marching_cubes(sdf, 0.0, spacing=(voxel_mm,) * 3, gradient_direction="ascent")
    mesh = trimesh.Trimesh(verts + lo, faces, process=True)
    # keep the largest piece (thin parts may leave tiny islands at coarse voxels)
    parts = mesh.split(only_watertight=False)
    mesh = max(parts, key=lambda m: len(m.vertices)) if len(parts) > 1 else mesh
    trimesh.smoothing.filter_taubin(mesh, iterations=smooth_iters)
    if mesh.volume < 0:
        mesh.invert()
    return np.asarray(mesh.vertices), np.asarray(mesh.faces, dtype=np.int64)


def skin_weights(verts, parents, pos, radii, num_joints: int, falloff_mm: float = 1.5, top_k: int = 4):
    """(V,J) weights: w ∝ exp(-(d_part - d_nearest)/falloff) over parts, summed onto driving joints,
    top-k per vertex, rows normalised to 1."""
    a, b, ra, rb, driver = segments(parents, pos, radii)
    d = part_distances(verts, a, b, ra, rb)
    w_part = np.exp(-(d - d.min(1, keepdims=True)) / falloff_mm)
    W = np.zeros((len(verts), num_joints))
    np.add.at(W.T, driver, w_part.T)
    if top_k < num_joints:
        kth = -np.sort(-W, axis=1)[:, top_k - 1: top_k]
        W[W < kth] = 0.0
    W[W < 1e-3] = 0.0
    return W / W.sum(1, keepdims=True)


def uv_atlas(verts, faces, weights, chart_of_joint=None):
    """Per-face cylindrical charts packed on a square grid.

    Each face goes to the chart of its dominant joint (``chart_of_joint`` (J,) merges e.g. a whole
    leg or the tail into one chart); each chart is unrolled around its principal axis.
    Returns uvs (T,2) in [0,1] and uv_faces (F,3). Seams are allowed (faces own their corners).
    """
    J = weights.shape[1]
    cmap = np.arange(J) if chart_of_joint is None else np.asarray(chart_of_joint)
    chart = cmap[weights[faces].sum(1).argmax(1)]
    charts = np.unique(chart)
    n = int(np.ceil(np.sqrt(len(charts))))
    uv = np.zeros((len(faces), 3, 2))
    for c_i, c in enumerate(charts):
        sel = np.nonzero(chart == c)[0]
        p = verts[faces[sel]]  # (n,3,3)
        centre = p.reshape(-1, 3).mean(0)
        q = p - centre
        _, _, vt = np.linalg.svd(q.reshape(-1, 3), full_matrices=False)
        axis, e1 = vt[0], vt[1]
        e2 = np.cross(axis, e1)
        along = q @ axis
        ang = np.arctan2(q @ e2, q @ e1)  # (n,3)
        # unwrap each face around its first corner so no face spans the whole chart
        ang = ang[:, :1] + (ang - ang[:, :1] + np.pi) % (2 * np.pi) - np.pi
        u = (along - along.min()) / max(np.ptp(along), 1e-9)
        v = (ang / (2 * np.pi) + 0.5 + 0.1) / 1.2  # angles may run past ±π by one face: margin
        row, col = divmod(c_i, n)
        pad = 0.04
        uv[sel, :, 0] = (col + pad + (1 - 2 * pad) * u) / n
        uv[sel, :, 1] = (row + pad + (1 - 2 * pad) * np.clip(v, 0, 1)) / n
    flat = uv.reshape(-1, 2).round(7)
    uvs, inv = np.unique(flat, axis=0, return_inverse=True)
    return uvs, inv.reshape(-1, 3)
