"""Differentiable marching tetrahedra (pure PyTorch, CPU and CUDA), as used by DMTet.

Sign convention (fixed; the DMTet renderer relies on it): the surface is the zero level set of
``sdf`` and **inside is sdf > 0** (density-like, as in kaolin's DMTet). A value of exactly 0
counts as outside, so every vertex is classified strictly and a crossing edge always has
``sdf_in > 0 >= sdf_out``; a vertex at 0 makes the crossing point land on that grid vertex
(several output vertices may then coincide and some triangles have zero area, but the
connectivity stays watertight).

Output: one vertex per sign-crossing grid edge, at the linear interpolation point
``p_in + t (p_out - p_in)``, ``t = sdf_in / (sdf_in - sdf_out)`` (the denominator is clamped
below by ``eps``; it is positive by construction, so the clamp keeps its sign). Crossing edges
are deduplicated over all tets, so neighbouring tets share the vertex and, for a surface that
closes inside the grid, every mesh edge belongs to exactly two faces. Faces are wound
counter-clockwise seen from outside (right-handed normals point from sdf > 0 to sdf <= 0),
provided every tet is positively oriented (as :func:`moremouse.geometry.tetgrid.tet_grid` makes them).

Gradients flow to ``verts`` (so a learned deformation of the grid trains) and to ``sdf`` through
the interpolation; the case lookup, deduplication and indexing run under ``torch.no_grad()``.
Only tets with a sign change (found with a cheap per-tet occupancy test) are processed.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import torch
from torch import Tensor

#: Tet-local edges: edge e joins corners TET_EDGES[e].
TET_EDGES = ((0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3))


def _orient(tri, pts: np.ndarray, outward: np.ndarray):
    """Reorder the tet-local edge triple ``tri`` so its right-handed normal points along ``outward``."""
    n = np.cross(pts[tri[1]] - pts[tri[0]], pts[tri[2]] - pts[tri[0]])
    return list(tri) if n @ outward > 0 else [tri[0], tri[2], tri[1]]


def _case_tables():
    """Triangle table for the 16 inside/outside cases of a positively oriented tet.

    Case code = Σ_i inside_i · 2^i. Returns num_tris (16,) and tris (16, 2, 3) tet-local edge ids
    (0 where unused). Built once on the reference tet (origin, e_x, e_y, e_z), orienting each
    triangle from the inside corners towards the outside ones at the edge midpoints; any
    positively oriented tet is an orientation-preserving affine image of it, so the table holds
    for all of them.
    """
    ref = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], dtype=np.float64)
    mid = np.array([(ref[a] + ref[b]) / 2 for a, b in TET_EDGES])
    edge_id = {frozenset(e): i for i, e in enumerate(TET_EDGES)}
    num = np.zeros(16, dtype=np.int64)
    tris = np.zeros((16, 2, 3), dtype=np.int64)
    for code in range(1, 15):
        ins = [i for i in range(4) if code >> i & 1]
        outs = [i for i in range(4) if not code >> i & 1]
        outward = ref[outs].mean(0) - ref[ins].mean(0)
        if len(ins) == 2:  # quad: cycle (a,c) (a,d) (b,d) (b,c), split along (a,c)-(b,d)
            (a, b), (c, d) = ins, outs
            cyc = [edge_id[frozenset(p)] for p in ((a, c), (a, d), (b, d), (b, c))]
            found = [cyc[:3], [cyc[0], cyc[2], cyc[3]]]
        else:
            lone = ins[0] if len(ins) == 1 else outs[0]
            found = [[edge_id[frozenset((lone, o))] for o in range(4) if o != lone]]
        num[code] = len(found)
        for k, tri in enumerate(found):
            tris[code, k] = _orient(tri, mid, outward)
    return num, tris


_NUM_TRIS, _TRIS = _case_tables()


class MarchingTetsResult(NamedTuple):
    """verts (M, 3) surface points (differentiable in grid verts and sdf); faces (F, 3) long,
    outward winding; edge_vertices (M, 2) long grid vertex pair (inside vertex, outside vertex)
    of the crossing edge each output vertex lies on; edge_weights (M,) the interpolation t
    (0 at the inside vertex, 1 at the outside one); face_tets (F,) long index into ``tets`` of
    the tet each face came from."""

    verts: Tensor
    faces: Tensor
    edge_vertices: Tensor
    edge_weights: Tensor
    face_tets: Tensor


def _empty(verts: Tensor, sdf: Tensor) -> MarchingTetsResult:
    """Zero-size result still attached to the autograd graph (``loss.backward()`` does not fail)."""
    long = dict(dtype=torch.long, device=verts.device)
    v = verts[:0] + sdf[:0, None]
    return MarchingTetsResult(v, torch.zeros(0, 3, **long), torch.zeros(0, 2, **long), sdf[:0] * 0,
                              torch.zeros(0, **long))


def _topology(sdf: Tensor, tets: Tensor):
    """Combinatorial part (no grad). sdf (N,), tets (T, 4) -> (edge_in (M,), edge_out (M,),
    faces (F, 3), face_tets (F,)) or None when no tet has a sign change."""
    n = sdf.shape[0]
    occ = sdf > 0
    occ_t = occ[tets]  # (T, 4) bool
    tet_ids = (occ_t.any(1) & ~occ_t.all(1)).nonzero().squeeze(1)
    if tet_ids.numel() == 0:
        return None
    vt, occ_v = tets[tet_ids], occ_t[tet_ids]  # (V, 4)
    code = (occ_v.long() << torch.arange(4, device=tets.device)).sum(1)  # (V,)
    local = torch.as_tensor(TET_EDGES, device=tets.device)  # (6, 2)
    pairs = vt[:, local]  # (V, 6, 2)
    occ_p = occ_v[:, local]  # (V, 6, 2)
    crossing = occ_p[..., 0] != occ_p[..., 1]  # (V, 6)
    inner = torch.where(occ_p[..., 0], pairs[..., 0], pairs[..., 1])
    outer = torch.where(occ_p[..., 0], pairs[..., 1], pairs[..., 0])
    key, inverse = torch.unique(inner[crossing] * n + outer[crossing], return_inverse=True)
    vmap = torch.full(crossing.shape, -1, dtype=torch.long, device=tets.device)
    vmap[crossing] = inverse
    num = torch.as_tensor(_NUM_TRIS, device=tets.device)[code]  # (V,)
    tri = torch.as_tensor(_TRIS, device=tets.device)[code]  # (V, 2, 3) local edge ids
    faces = torch.gather(vmap, 1, tri.reshape(-1, 6)).reshape(-1, 2, 3)
    keep = num[:, None] > torch.arange(2, device=tets.device)  # (V, 2)
    face_tets = tet_ids[:, None].expand(-1, 2)[keep]
    return key // n, key % n, faces[keep], face_tets


def marching_tets(verts: Tensor, sdf: Tensor, tets: Tensor, eps: float = 1e-10) -> MarchingTetsResult:
    """Extract the zero level set of ``sdf`` (inside: sdf > 0) over a tet mesh.

    Args:
        verts: (N, 3) grid vertex positions (e.g. a deformed :func:`tet_grid`), float.
        sdf: (N,) signed values at the vertices, same dtype/device as ``verts``.
        tets: (T, 4) long vertex indices, positively oriented.
        eps: lower clamp of the positive interpolation denominator ``sdf_in - sdf_out``.
    Returns:
        :class:`MarchingTetsResult`; empty (0-row) tensors when no edge changes sign.
    """
    if verts.ndim != 2 or verts.shape[1] != 3 or sdf.shape != verts.shape[:1]:
        raise ValueError(f"marching_tets expects verts (N,3) and sdf (N,), got {tuple(verts.shape)} "
                         f"and {tuple(sdf.shape)}")
    if tets.ndim != 2 or tets.shape[1] != 4:
        raise ValueError(f"marching_tets expects tets (T,4), got {tuple(tets.shape)}")
    with torch.no_grad():
        topo = _topology(sdf.detach(), tets.long())
    if topo is None:
        return _empty(verts, sdf)
    e_in, e_out, faces, face_tets = topo
    s_in, s_out = sdf[e_in], sdf[e_out]
    t = s_in / (s_in - s_out).clamp_min(eps)  # in [0, 1]: s_in > 0 >= s_out
    p_in = verts[e_in]
    out = p_in + t[:, None] * (verts[e_out] - p_in)
    return MarchingTetsResult(out, faces, torch.stack([e_in, e_out], 1), t, face_tets)
