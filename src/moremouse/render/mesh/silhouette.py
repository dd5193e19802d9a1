"""Hard silhouettes of meshes: the mesh renderer's z-buffer coverage without any shading.

For masks only (visual hulls, fitted-mesh masks, pose retrieval) the renderer's interpolation,
normals and colours are wasted work; the rasterizer's per-face setup is what the remaining cost
scales with, so a closed mesh is rasterized with the faces of one screen orientation only: the
faces turned towards the camera, or those turned away (which depends on the winding), each cover
exactly a closed surface's silhouette (every ray through it enters and leaves the surface once
more), with about half the faces.
"""

from __future__ import annotations

from typing import Optional

import torch
from torch import Tensor

from ...cameras import Cameras
from .project import batch_vertices, check_faces, project_to_screen
from .raster import rasterize


def is_closed(faces: Tensor) -> bool:
    """Whether a triangle mesh is closed: every undirected edge is shared by exactly two faces."""
    f = faces.reshape(-1, 3).long()
    if f.numel() == 0:
        return False
    edges = torch.cat([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]).sort(1).values
    _, counts = torch.unique(edges, dim=0, return_counts=True)
    return bool((counts == 2).all())


def silhouette_masks(vertices: Tensor, faces: Tensor, cameras: Cameras, *, cull: Optional[bool] = None,
                     distort: bool = True, pixel_center: float = 0.5) -> Tensor:
    """(N,H,W) bool coverage of a mesh in N cameras (pixel centres inside a face, as the renderer's
    hard ``mask``).

    Args:
        vertices: (V,3) one mesh for every camera, or (N,V,3) one mesh per camera (world units).
        faces: (F,3) long.
        cameras: N cameras of one image size.
        cull: rasterize only the faces of positive signed screen area, one camera at a time (the
            same coverage for a closed mesh, about half the per-face work); None = when the
            mesh is closed (:func:`is_closed`); False = every face, all cameras in one pass.
        distort, pixel_center: as :class:`~moremouse.render.mesh.MeshRenderer`.
    """
    n = len(cameras)
    verts = batch_vertices(vertices, n)
    faces = check_faces(faces.to(verts.device), verts.shape[1])
    if cull is None:
        cull = is_closed(faces)
    xy, z = project_to_screen(verts, cameras, distort)
    h, w = cameras.height, cameras.width
    if not cull:
        return rasterize(xy, z, faces, h, w, near=cameras.near, far=cameras.far, pixel_center=pixel_center).mask
    p = xy[:, faces]  # (N,F,3,2)
    e1, e2 = p[:, :, 1] - p[:, :, 0], p[:, :, 2] - p[:, :, 0]
    front = e1[..., 0] * e2[..., 1] - e1[..., 1] * e2[..., 0] > 0  # (N,F) signed screen area
    out = [rasterize(xy[i:i + 1], z[i:i + 1], faces[front[i]], h, w, near=cameras.near, far=cameras.far,
                     pixel_center=pixel_center).mask for i in range(n)]
    return torch.cat(out) if out else torch.zeros(0, h, w, dtype=torch.bool, device=verts.device)


__all__ = ["is_closed", "silhouette_masks"]
