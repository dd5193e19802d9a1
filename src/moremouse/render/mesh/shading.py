"""Face and smooth vertex normals of batched meshes (differentiable)."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor


def face_normals(verts: Tensor, faces: Tensor, unit: bool = True) -> Tensor:
    """verts (N,V,3), faces (F,3) -> (N,F,3) normals (right-handed winding; area-weighted if not unit)."""
    v0, v1, v2 = verts[:, faces[:, 0]], verts[:, faces[:, 1]], verts[:, faces[:, 2]]
    n = torch.cross(v1 - v0, v2 - v0, dim=-1)
    return F.normalize(n, dim=-1, eps=1e-12) if unit else n


def vertex_normals(verts: Tensor, faces: Tensor) -> Tensor:
    """verts (N,V,3), faces (F,3) -> (N,V,3) unit area-weighted smooth vertex normals."""
    fn = face_normals(verts, faces, unit=False)  # |cross| = 2 * area: area weighting for free
    out = torch.zeros_like(verts)
    for k in range(3):
        out = out.index_add(1, faces[:, k], fn)
    return F.normalize(out, dim=-1, eps=1e-12)
