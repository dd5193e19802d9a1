"""Hard z-buffered rasterization in pure PyTorch with screen-space tile binning.

Each face is binned into the ``tile_size``² pixel tiles its screen bounding box touches; every
(face, tile) pair then evaluates its barycentric edge functions and 1/z on the tile's pixel
centres as one batched matmul ``(C,4,3) @ (3,T²)``. Covered samples are compacted and the
z-buffer is a ``scatter_reduce(amax)`` over 1/z (linear in screen space). Pairs are processed in
chunks of ``faces_per_chunk`` so memory stays bounded for any mesh/image size.
This pass is not differentiable; :mod:`.interp` recomputes barycentrics with gradients.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

from ...errors import ConfigError
from .project import face_valid, flat_faces


@dataclass
class Fragments:
    """Per-pixel rasterization result for N images of H×W.

    Attributes:
        face_id: (N,H,W) long index into faces (per camera, 0..F-1), -1 where empty.
        bary: (N,H,W,3) perspective-correct barycentrics of the visible face (0 where empty).
        depth: (N,H,W) camera-space z of the visible surface (0 where empty).
    """

    face_id: Tensor
    bary: Tensor
    depth: Tensor

    @property
    def mask(self) -> Tensor:
        """(N,H,W) bool coverage."""
        return self.face_id >= 0


def edge_coefficients(xy_f: Tensor) -> Tensor:
    """Affine barycentric coefficients of screen triangles.

    Args:
        xy_f: (G,3,2) screen vertices of G faces.
    Returns:
        (G,3,3): row i = (a_i, b_i, c_i) with w_i(x, y) = a_i x + b_i y + c_i (sums to 1;
        inf/nan for degenerate faces, which callers drop).
    """
    x, y = xy_f[..., 0], xy_f[..., 1]
    j, k = [1, 2, 0], [2, 0, 1]  # cyclic (i, j, k)
    area2 = (x[:, 1] - x[:, 0]) * (y[:, 2] - y[:, 0]) - (x[:, 2] - x[:, 0]) * (y[:, 1] - y[:, 0])
    a = y[:, j] - y[:, k]
    b = x[:, k] - x[:, j]
    c = x[:, j] * y[:, k] - x[:, k] * y[:, j]
    return torch.stack([a, b, c], -1) / area2[:, None, None]


def _pairs(i0: Tensor, i1: Tensor, j0: Tensor, j1: Tensor, tile: int):
    """Expand per-face pixel bboxes [i0,i1]×[j0,j1] (x, y, inclusive) into (face, tile_x, tile_y)."""
    tx0, tx1, ty0, ty1 = i0 // tile, i1 // tile, j0 // tile, j1 // tile
    ntx, nty = tx1 - tx0 + 1, ty1 - ty0 + 1
    count = ntx * nty
    face = torch.repeat_interleave(torch.arange(len(count), device=count.device), count)
    start = torch.cumsum(count, 0) - count
    off = torch.arange(face.numel(), device=count.device) - start[face]
    return face, tx0[face] + off % ntx[face], ty0[face] + off // ntx[face]


@torch.no_grad()
def rasterize(xy: Tensor, z: Tensor, faces: Tensor, height: int, width: int, *, tile_size: int = 8,
              faces_per_chunk: int = 8192, near: float = 0.01, far: float = 1.0e4,
              pixel_center: float = 0.5) -> Fragments:
    """Z-buffered triangle rasterization.

    Args:
        xy: (N,V,2) vertex pixel coordinates (e.g. from :meth:`Cameras.project`).
        z: (N,V) vertex camera depths.
        faces: (F,3) long vertex indices.
        height, width: image size.
        tile_size: binning tile edge in pixels.
        faces_per_chunk: (face, tile) pairs evaluated at once; bounds memory to about
            ``faces_per_chunk * tile_size² * 24`` bytes.
        near, far: faces touching z < near are dropped; samples beyond far are rejected.
        pixel_center: sub-pixel offset of pixel centres (0.5: pixel (i, j) is sampled at
            (j + 0.5, i + 0.5), as :meth:`Cameras.pixel_rays`; 0.0: OpenCV integer centres).
    Returns:
        :class:`Fragments` with face ids, perspective-correct barycentrics and depth.
    """
    from .interp import perspective_barycentrics  # one barycentric helper for hard + soft paths

    n, v = z.shape
    T = int(tile_size)
    if T < 1 or faces_per_chunk < 1:
        raise ConfigError("tile_size and faces_per_chunk must be positive")
    dev = xy.device
    gfaces = flat_faces(faces, n, v)  # (G,3)
    xy64 = xy.detach().double().reshape(-1, 2)
    z64 = z.detach().double().reshape(-1)
    xy_f, z_f = xy64[gfaces], z64[gfaces]  # (G,3,2), (G,3)
    coef = edge_coefficients(xy_f)  # (G,3,3)
    zinv = torch.einsum("gi,gic->gc", 1.0 / z_f.clamp_min(near), coef)  # (G,3): 1/z affine in screen
    coef = torch.cat([coef, zinv[:, None]], 1)  # (G,4,3)

    # pixel-centre bbox of each face, clipped to the image; empty boxes and bad faces are culled
    lo, hi = xy_f.amin(1) - pixel_center, xy_f.amax(1) - pixel_center
    i0, j0 = torch.ceil(lo[:, 0]).clamp_min(0), torch.ceil(lo[:, 1]).clamp_min(0)
    i1, j1 = torch.floor(hi[:, 0]).clamp_max(width - 1), torch.floor(hi[:, 1]).clamp_max(height - 1)
    keep = face_valid(z_f, near, far) & torch.isfinite(coef).all(-1).all(-1) & (i0 <= i1) & (j0 <= j1)
    gid = keep.nonzero().squeeze(1)
    face, tx, ty = _pairs(i0[gid].long(), i1[gid].long(), j0[gid].long(), j1[gid].long(), T)
    face = gid[face]  # global face id of each (face, tile) pair

    nty, ntx = -(-height // T), -(-width // T)
    hp, wp = nty * T, ntx * T  # padded canvas: tiles never need an image-bounds test
    ly, lx = torch.meshgrid(torch.arange(T, device=dev), torch.arange(T, device=dev), indexing="ij")
    ly, lx = ly.reshape(-1), lx.reshape(-1)
    L = torch.stack([lx + pixel_center, ly + pixel_center, torch.ones_like(lx)]).to(torch.float32)  # (3,T²)
    local_off = ly * wp + lx
    cam = face // faces.shape[0]
    f32 = torch.float32
    pix_all, zi_all, fid_all = [], [], []
    for s in range(0, face.numel(), faces_per_chunk):
        fc, txc, tyc = face[s:s + faces_per_chunk], tx[s:s + faces_per_chunk], ty[s:s + faces_per_chunk]
        ox, oy = (txc * T).double(), (tyc * T).double()
        cf = coef[fc].clone()  # fold the tile origin into c so the GEMM sees small local coords
        cf[..., 2] += cf[..., 0] * ox[:, None] + cf[..., 1] * oy[:, None]
        w = torch.matmul(cf.to(f32), L)  # (C,4,T²)
        inside = (w[:, :3].amin(1) >= 0) & (w[:, 3] >= 1.0 / far)
        pi, li = inside.nonzero(as_tuple=True)
        base = (cam[s:s + faces_per_chunk] * hp + tyc * T) * wp + txc * T
        pix_all.append(base[pi] + local_off[li])
        zi_all.append(w[pi, 3, li])
        fid_all.append(fc[pi])
    pix = torch.cat(pix_all) if pix_all else torch.zeros(0, dtype=torch.long, device=dev)
    zi = torch.cat(zi_all) if zi_all else torch.zeros(0, dtype=f32, device=dev)
    fid = torch.cat(fid_all) if fid_all else torch.zeros(0, dtype=torch.long, device=dev)

    zbuf = torch.zeros(n * hp * wp, dtype=f32, device=dev).scatter_reduce_(0, pix, zi, "amax")
    win = zi == zbuf[pix]  # ties (shared edges) resolved deterministically by the larger face id
    gbuf = torch.full((n * hp * wp,), -1, dtype=torch.long, device=dev)
    gbuf.scatter_reduce_(0, pix[win], fid[win], "amax")
    gbuf = gbuf.view(n, hp, wp)[:, :height, :width].contiguous()

    bary, depth = perspective_barycentrics(xy, z, gfaces, gbuf, pixel_center)
    face_id = torch.where(gbuf >= 0, gbuf % max(faces.shape[0], 1), gbuf)
    return Fragments(face_id, bary, depth)
