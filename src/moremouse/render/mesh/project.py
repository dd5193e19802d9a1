"""Vertex projection to screen space and per-face culling (near/far planes, degenerate faces)."""

from __future__ import annotations

from typing import Tuple

import torch
from torch import Tensor

from ...cameras import Cameras


def batch_vertices(vertices: Tensor, n: int) -> Tensor:
    """(V,3) shared or (N,V,3) per-camera vertices -> (N,V,3)."""
    if vertices.dim() == 2 and vertices.shape[-1] == 3:
        return vertices.unsqueeze(0).expand(n, -1, -1)
    if vertices.dim() == 3 and vertices.shape[0] == n and vertices.shape[-1] == 3:
        return vertices
    raise ValueError(f"vertices must be (V,3) or (N={n},V,3), got {tuple(vertices.shape)}")


def check_faces(faces: Tensor, num_vertices: int) -> Tensor:
    """Validate (F,3) integer faces indexing ``num_vertices`` vertices; returns them as long."""
    if faces.dim() != 2 or faces.shape[-1] != 3 or faces.dtype.is_floating_point:
        raise ValueError(f"faces must be an (F,3) integer tensor, got {tuple(faces.shape)} {faces.dtype}")
    faces = faces.long()
    if faces.numel() and (int(faces.min()) < 0 or int(faces.max()) >= num_vertices):
        raise ValueError(f"faces index vertices outside [0, {num_vertices})")
    return faces


def project_to_screen(vertices: Tensor, cameras: Cameras, distort: bool = True) -> Tuple[Tensor, Tensor]:
    """Project vertices with :meth:`Cameras.project` (lens distortion applied per vertex).

    Args:
        vertices: (V,3) or (N,V,3) world points.
    Returns:
        xy: (N,V,2) pixel coordinates; z: (N,V) camera depth. Differentiable.
    """
    return cameras.project(vertices, distort=distort)


def flat_faces(faces: Tensor, n: int, num_vertices: int) -> Tensor:
    """(F,3) faces -> (N*F,3) indices into the flattened (N*V) vertex array (camera-major)."""
    off = torch.arange(n, device=faces.device, dtype=torch.long)[:, None, None] * num_vertices
    return (faces[None] + off).reshape(-1, 3)


def face_valid(z_f: Tensor, near: float, far: float) -> Tensor:
    """(G,3) per-face vertex depths -> (G,) bool: drop faces that touch the near plane (or lie
    behind it), that lie entirely beyond ``far``, or that have non-finite depth.

    Dropping (not clipping) near-plane faces keeps the projection free of the z -> 0 blow-up.
    """
    finite = torch.isfinite(z_f).all(-1)
    return finite & (z_f >= near).all(-1) & (z_f <= far).any(-1)
