"""Soft (antialiased) silhouettes: coverage from signed pixel-to-edge distances near the boundary.

Only pixels within ``r = ceil(3 sigma)`` px of the hard silhouette get a soft value. Their
candidate faces are the faces visible in their (2r+1)² neighbourhood of the hard face-id map.
* Outside pixels: alpha = sigmoid(-d / sigma), d = distance to the nearest candidate triangle.
* Inside pixels: alpha = sigmoid(+d / sigma), d = distance to the nearest *silhouette* edge
  among the candidates' edges: a contour edge (its neighbour face across it faces the other way
  on screen, or it has none) whose outer side, probed 1 px out, is background.
Both sides meet at 0.5 on the edge, so alpha is continuous as an edge sweeps over a pixel, and
the distances are differentiable functions of the projected vertices. Occlusion edges inside
the silhouette (e.g. a limb over the body) stay hard.
"""

from __future__ import annotations

import math
from typing import NamedTuple, Optional

import torch
import torch.nn.functional as F
from torch import Tensor

from ...errors import ConfigError
from .interp import perspective_correct, pixel_xy, screen_barycentrics


class SoftCoverage(NamedTuple):
    """alpha (N,H,W) soft coverage; for the outside band pixels ``out_vis`` (N,H,W) bool, their
    nearest face ``out_g`` (Q,) (flat id) and the perspective-correct barycentrics ``out_bary``
    (Q,3) of the nearest point on it (used to antialias colours)."""

    alpha: Tensor
    out_vis: Tensor
    out_g: Tensor
    out_bary: Tensor


def _segment_distance(p: Tensor, a: Tensor, b: Tensor):
    """Distance from p to segments [a,b] (broadcast, last dim 2) and the nearest points."""
    ab = b - a
    t = ((p - a) * ab).sum(-1) / (ab * ab).sum(-1).clamp_min(1e-12)
    q = a + t.clamp(0, 1).unsqueeze(-1) * ab
    return ((p - q).pow(2).sum(-1) + 1e-12).sqrt(), q


def edge_neighbors(faces: Tensor) -> Tensor:
    """(F,3) faces -> (F,3) the face across edge i = (v_i, v_{i+1}), -1 on open boundaries
    (non-manifold edges keep one arbitrary partner)."""
    nf = faces.shape[0]
    e = torch.stack([faces, faces.roll(-1, dims=1)], -1).reshape(-1, 2)  # (3F,2), row 3f+i
    key = e.amin(1) * (int(faces.max()) + 1 if nf else 1) + e.amax(1)
    key, order = torch.sort(key, stable=True)
    same = (key[1:] == key[:-1]).nonzero().squeeze(1)
    nb = torch.full((3 * nf,), -1, dtype=torch.long, device=faces.device)
    nb[order[same]] = order[same + 1] // 3
    nb[order[same + 1]] = order[same] // 3
    return nb.view(nf, 3)


def _window_pairs(gbuf: Tensor, idx: Tensor, r: int):
    """Unique (row, face) pairs: the faces visible in the (2r+1)² window around pixels idx (B,3)."""
    _, h, w = gbuf.shape
    d = torch.arange(-r, r + 1, device=gbuf.device)
    oy, ox = torch.meshgrid(d, d, indexing="ij")
    yy = (idx[:, 1:2] + oy.reshape(1, -1)).clamp(0, h - 1)
    xx = (idx[:, 2:3] + ox.reshape(1, -1)).clamp(0, w - 1)
    cand = gbuf[idx[:, :1].expand_as(yy), yy, xx]  # (B,K²)
    rows = torch.arange(idx.shape[0], device=gbuf.device)[:, None].expand_as(cand)
    ok = cand >= 0
    return _unique_pairs(rows[ok], cand[ok])


def _unique_pairs(rows: Tensor, faces: Tensor):
    span = int(faces.max()) + 1 if faces.numel() else 1
    key = torch.unique(rows * span + faces)  # windows overlap: most candidates repeat
    return key // span, key % span


def _edges(xy_flat: Tensor, gfaces: Tensor, faces: Tensor, p: Tensor):
    """Triangles (P,3,2) of faces (P,), distances (P,3) from points p (P,2) to their edges
    i = (v_i, v_i+1) and the nearest edge points (P,3,2)."""
    tri = xy_flat[gfaces[faces]]
    dist, q = _segment_distance(p[:, None, :], tri, tri.roll(-1, dims=1))
    return tri, dist, q


@torch.no_grad()
def _silhouette_edges(tri: Tensor, q: Tensor, faces: Tensor, cam: Tensor, area: Tensor, nbrs: Tensor,
                      hard: Tensor, pixel_center: float) -> Tensor:
    """(P,3) bool: edge is a contour (the face across it faces the other way on screen, or there
    is none) and the pixel 1 px beyond it (at the nearest point q) is background."""
    nf = nbrs.shape[0]
    nb = nbrs[faces % nf]  # (P,3)
    gnb = (faces // nf)[:, None] * nf + nb.clamp_min(0)
    contour = (nb < 0) | (torch.sign(area[gnb]) != torch.sign(area[faces])[:, None])
    a, b, c = tri, tri.roll(-1, dims=1), tri.roll(-2, dims=1)
    e = b - a
    nrm = torch.stack([e[..., 1], -e[..., 0]], -1)
    nrm = F.normalize(torch.where(((c - a) * nrm).sum(-1, keepdim=True) > 0, -nrm, nrm), dim=-1)
    probe = torch.round(q + nrm - pixel_center).long()  # pixel 1 px out, away from the face
    px, py = probe[..., 0], probe[..., 1]
    _, h, w = hard.shape
    inimg = (px >= 0) & (px < w) & (py >= 0) & (py < h)
    bg = ~hard[cam[:, None].expand_as(px), py.clamp(0, h - 1), px.clamp(0, w - 1)] | ~inimg
    return contour & bg


def _row_min(values: Tensor, rows: Tensor, num_rows: int, big: float) -> Tensor:
    """Per-row minimum (differentiable) of values (P,) grouped by rows (P,); ``big`` if empty."""
    return values.new_full((num_rows,), big).scatter_reduce(0, rows, values, "amin", include_self=True)


def soft_coverage(xy: Tensor, z: Tensor, gfaces: Tensor, gbuf: Tensor, sigma: float,
                  pixel_center: float = 0.5, face_ok: Optional[Tensor] = None) -> SoftCoverage:
    """Soft silhouette of a hard rasterization.

    Args:
        xy: (N,V,2) projected vertices (differentiable); z: (N,V) depths;
        gfaces: (N*F,3) flat faces; gbuf: (N,H,W) flat face id map (-1 empty);
        sigma: softness in pixels (> 0).
        face_ok: (N*F,) bool faces that may contribute edges (e.g. not clipped by the near plane;
            default: finite screen coordinates). Visible faces are always ok.
    """
    if sigma <= 0:
        raise ConfigError(f"soft_sigma must be > 0 pixels, got {sigma}")
    n = gbuf.shape[0]
    r = max(1, math.ceil(3 * sigma))
    hard = gbuf >= 0
    m = hard[:, None].to(xy.dtype)
    dil = F.max_pool2d(m, 2 * r + 1, 1, r)[:, 0] > 0
    ero = -F.max_pool2d(-m, 2 * r + 1, 1, r)[:, 0] > 0
    alpha = hard.to(xy.dtype)
    xy_flat = xy.reshape(-1, 2)
    big = 1e4  # "no edge within reach": sigmoid saturates, gradient 0

    # outside band: distance to the nearest visible candidate triangle
    out_vis = dil & ~hard
    oidx = out_vis.nonzero()
    rows, fc = _window_pairs(gbuf, oidx, r)
    tri, dist, q = _edges(xy_flat, gfaces, fc, pixel_xy(oidx, pixel_center, xy.dtype)[rows])
    dpair = dist.amin(-1)
    dpix = _row_min(dpair, rows, oidx.shape[0], big)
    alpha = alpha.index_put((oidx[:, 0], oidx[:, 1], oidx[:, 2]), torch.sigmoid(-dpix / sigma))
    with torch.no_grad():  # one winning pair per pixel (ties -> last)
        win = dpair == dpix[rows]
        best = torch.full_like(dpix, -1, dtype=torch.long).scatter_reduce(
            0, rows[win], torch.arange(rows.numel(), device=rows.device)[win], "amax")
    g = fc[best]
    qn = q[best, dist[best].argmin(-1)]  # nearest point on the nearest face (Q,2)
    wq = screen_barycentrics(tri[best], qn).clamp_min(0)
    wq = wq / wq.sum(-1, keepdim=True).clamp_min(1e-12)
    bq, _ = perspective_correct(wq, z.reshape(-1)[gfaces[g]])

    # inside band: distance to the nearest silhouette edge of the candidates or their neighbours
    # (the contour face next to a silhouette is often a sliver that covers no pixel centre)
    iidx = (hard & ~ero).nonzero()
    if iidx.shape[0]:
        nf = gfaces.shape[0] // n
        nbrs = edge_neighbors(gfaces[:nf])
        rows, fc = _window_pairs(gbuf, iidx, r)
        nb = nbrs[fc % nf]
        if face_ok is None:
            face_ok = torch.isfinite(xy.detach().reshape(-1, 2)[gfaces]).all(-1).all(-1)
        gnb = (fc // nf)[:, None] * nf + nb.clamp_min(0)
        ok = (nb >= 0) & face_ok[gnb]  # neighbours of visible faces may be near-clipped garbage
        rows, fc = _unique_pairs(torch.cat([rows, rows[:, None].expand_as(nb)[ok]]),
                                 torch.cat([fc, gnb[ok]]))
        with torch.no_grad():
            xf = xy.detach().reshape(-1, 2)[gfaces]
            area = (xf[:, 1, 0] - xf[:, 0, 0]) * (xf[:, 2, 1] - xf[:, 0, 1]) \
                - (xf[:, 2, 0] - xf[:, 0, 0]) * (xf[:, 1, 1] - xf[:, 0, 1])
        tri, dist, q = _edges(xy_flat, gfaces, fc, pixel_xy(iidx, pixel_center, xy.dtype)[rows])
        sil = _silhouette_edges(tri.detach(), q.detach(), fc, iidx[rows, 0], area, nbrs, hard, pixel_center)
        d_in = _row_min(torch.where(sil, dist, torch.full_like(dist, big)).amin(-1), rows, iidx.shape[0], big)
        alpha = alpha.index_put((iidx[:, 0], iidx[:, 1], iidx[:, 2]), torch.sigmoid(d_in / sigma))
    # rows of (g, bq) follow out_vis.nonzero() (row-major), as oidx does
    return SoftCoverage(alpha, out_vis, g, bq)
