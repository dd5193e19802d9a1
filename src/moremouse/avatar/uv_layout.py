"""UV layout of the avatar: one Gaussian per valid texel of the body's UV atlas (AGAM, paper Sec. "Gaussian
Mouse Avatar": "mapping each valid texel in the UV space to a corresponding Gaussian point").

The body mesh is rasterized once in UV space with the project's mesh rasterizer
(:func:`moremouse.render.mesh.raster.rasterize`, UV coordinates passed as 2D screen positions at a
constant depth, so barycentrics are affine in UV). Every covered texel stores its face, barycentrics,
rest position μ0, interpolated skinning weights and geodesic-embedding colour.

Faces smaller than a texel (or hidden under an overlapping UV chart) may cover no texel centre. So
that every face owns at least one Gaussian, each uncovered face gets one *extra* Gaussian at its UV
centroid (ours: the paper does not say how it treats them); it reads the predicted maps at the texel
that contains its centroid. ``fallback`` marks these.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Optional

import torch
from torch import Tensor

from ..render.mesh.raster import rasterize


@dataclass
class UVLayout:
    """Per-Gaussian UV data (N Gaussians: valid texels, then fallback ones), all tensors.

    Attributes:
        resolution: U (the maps are U×U).
        pixel: (N,) long flat index row·U + col of the map texel each Gaussian reads.
        face_id: (N,) long face of the body mesh.
        bary: (N,3) barycentrics in that face (corner order of ``body.faces``).
        vert_idx: (N,3) long mesh vertex indices of the face.
        mu0: (N,3) rest-pose positions (mm).
        weights: (N,J) interpolated skinning weights (rows sum to 1).
        embedding: (N,E) interpolated per-vertex embedding colours (E = 0 without an embedding).
        texel_mm: (N,) edge length in mm that one texel spans on the surface of its face.
        fallback: (N,) bool, True for the extra Gaussians of uncovered faces.
        valid: (U,U) bool texels covered by the rasterization.
    """

    resolution: int
    pixel: Tensor
    face_id: Tensor
    bary: Tensor
    vert_idx: Tensor
    mu0: Tensor
    weights: Tensor
    embedding: Tensor
    texel_mm: Tensor
    fallback: Tensor
    valid: Tensor

    @property
    def num_gaussians(self) -> int:
        return int(self.pixel.shape[0])

    @property
    def num_texels(self) -> int:
        return int(self.valid.sum())

    def tensors(self) -> dict:
        return {f.name: getattr(self, f.name) for f in fields(self) if f.name != "resolution"}

    def scatter(self, values: Tensor) -> Tensor:
        """(B,N,C) per-Gaussian values -> (B,C,U,U) map (texels of the grid Gaussians; zeros elsewhere;
        a fallback Gaussian writes only a texel no grid Gaussian covers)."""
        B, N, C = values.shape
        U = self.resolution
        order = torch.cat([torch.nonzero(self.fallback).squeeze(1), torch.nonzero(~self.fallback).squeeze(1)])
        out = values.new_zeros(B, U * U, C)
        out = out.index_copy(1, self.pixel[order], values[:, order])  # grid texels written last win
        return out.permute(0, 2, 1).reshape(B, C, U, U)

    def gather(self, maps: Tensor) -> Tensor:
        """(B,C,U,U) maps -> (B,N,C) values at each Gaussian's texel."""
        B, C = maps.shape[:2]
        return maps.reshape(B, C, -1)[:, :, self.pixel].permute(0, 2, 1)


def _face_texel_mm(verts: Tensor, faces: Tensor, uvs: Tensor, uv_faces: Tensor, U: int) -> Tensor:
    """(F,) mm per texel edge: sqrt(3D area / UV area) of each face, times 1/U."""
    p = verts[faces].double()
    q = uvs[uv_faces].double()
    a3 = torch.linalg.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]).norm(dim=-1) / 2
    d1, d2 = q[:, 1] - q[:, 0], q[:, 2] - q[:, 0]
    a2 = (d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0]).abs() / 2
    ratio = torch.where(a2 > 1e-14, (a3 / a2.clamp_min(1e-14)).sqrt(), torch.zeros_like(a3))
    med = ratio[a2 > 1e-14].median() if bool((a2 > 1e-14).any()) else torch.tensor(1.0, dtype=ratio.dtype)
    # degenerate or squeezed UV triangles (seams, clipped charts): kept within [1/3, 3] x the typical ratio
    ratio = torch.where(a2 > 1e-14, ratio, med).clamp(med / 3, med * 3)
    return (ratio / U).float()


def texel_attributes(bary: Tensor, vert_idx: Tensor, vertices: Tensor, weights: Tensor,
                     embedding: Optional[Tensor] = None):
    """Barycentric blends at N texels: bary (N,3), vert_idx (N,3) into vertices (V,3), weights (V,J),
    embedding (V,E) or None -> mu0 (N,3), skinning weights (N,J) (rows renormalised to 1), embedding (N,E)."""
    mu0 = torch.einsum("nk,nkc->nc", bary, vertices[vert_idx])
    w = torch.einsum("nk,nkj->nj", bary, weights[vert_idx])
    w = w / w.sum(-1, keepdim=True).clamp_min(1e-12)
    emb = (torch.einsum("nk,nkc->nc", bary, embedding.detach().float().cpu()[vert_idx]) if embedding is not None
           else torch.zeros(len(bary), 0))
    return mu0, w, emb


@torch.no_grad()
def build_uv_layout(rest_vertices: Tensor, faces: Tensor, uvs: Tensor, uv_faces: Tensor, skin_weights: Tensor,
                    resolution: int, embedding: Optional[Tensor] = None) -> UVLayout:
    """Rasterize the mesh in UV space at ``resolution``² and gather per-texel data.

    Args:
        rest_vertices: (V,3) rest mesh (mm); faces: (F,3) long; uvs: (T,2) in [0,1], v up;
        uv_faces: (F,3) long into uvs; skin_weights: (V,J) dense; resolution: U >= 2;
        embedding: optional (V,E) per-vertex embedding colours.
    Returns:
        :class:`UVLayout` (on the CPU).
    """
    U = int(resolution)
    if U < 2:
        raise ValueError(f"UV resolution must be >= 2, got {U}")
    verts = rest_vertices.detach().float().cpu()
    faces, uvs, uv_faces = faces.cpu().long(), uvs.detach().float().cpu(), uv_faces.cpu().long()
    W = skin_weights.detach().float().cpu()
    if W.is_sparse:
        W = W.to_dense()
    F = faces.shape[0]
    # UV -> pixel coordinates: x = u·U, y = (1 - v)·U (row 0 at v = 1, as the body textures)
    xy = torch.stack([uvs[:, 0] * U, (1.0 - uvs[:, 1]) * U], -1)[None]
    frag = rasterize(xy, torch.ones(1, xy.shape[1]), uv_faces, U, U, tile_size=16)
    fid = frag.face_id[0].reshape(-1)
    valid = fid >= 0
    pix = torch.nonzero(valid).squeeze(1)
    face_id = fid[pix]
    bary = frag.bary[0].reshape(-1, 3)[pix].float()
    bary = (bary.clamp_min(0) / bary.clamp_min(0).sum(-1, keepdim=True).clamp_min(1e-12))
    # faces without a texel: one Gaussian at the UV centroid
    covered = torch.zeros(F, dtype=torch.bool)
    covered[face_id] = True
    missing = torch.nonzero(~covered).squeeze(1)
    cxy = xy[0][uv_faces[missing]].mean(1)  # (M,2)
    col = cxy[:, 0].floor().long().clamp(0, U - 1)
    row = cxy[:, 1].floor().long().clamp(0, U - 1)
    pixel = torch.cat([pix, row * U + col])
    face_id = torch.cat([face_id, missing])
    bary = torch.cat([bary, torch.full((len(missing), 3), 1.0 / 3.0)])
    fallback = torch.cat([torch.zeros(len(pix), dtype=torch.bool), torch.ones(len(missing), dtype=torch.bool)])
    vidx = faces[face_id]
    mu0, w, emb = texel_attributes(bary, vidx, verts, W, embedding)
    texel_mm = _face_texel_mm(verts, faces, uvs, uv_faces, U)[face_id]
    return UVLayout(U, pixel, face_id, bary, vidx, mu0, w, emb, texel_mm, fallback, valid.reshape(U, U))


__all__ = ["UVLayout", "build_uv_layout", "texel_attributes"]
