"""Triplane DMTet renderer (registry kind ``volume_renderer``, key ``dmtet``): stage 2 of the paper.

Geometry: a conforming tetrahedral grid of the cube [-grid_bound, grid_bound]³
(:func:`moremouse.geometry.tetgrid.tet_grid`, ``grid_resolution`` cells per axis). At each grid
vertex the field gives a signed value s = head(x) + ``sdf_bias`` (paper: SDF bias -4.0) and an
offset. ``sdf_source: density`` (default) reads the stage-1 density head, so stage 2 starts at the
stage-1 shape's level set head = -sdf_bias, i.e. σ = act(-sdf_bias + density_bias) (= e³ ≈ 20 per
unit length with the paper's biases); ``sdf_source: sdf`` reads a separate ``sdf`` head.
**Sign: s > 0 inside** (density-like, as kaolin's DMTet). Vertices move by
``deformation_fraction`` · cell · (deformation head / its bound), i.e. at most that fraction of a
cell. Differentiable marching tetrahedra (:func:`moremouse.geometry.marching_tets.marching_tets`)
extracts the surface mesh.

Appearance: the mesh is rasterized by the project's mesh renderer
(:class:`moremouse.render.mesh.renderer.MeshRenderer`) with soft silhouettes; each covered pixel's
surface point (the interpolated vertex positions) is looked up in the same triplane field for colour
and embedding. Silhouette gradients reach the geometry through the soft coverage (signed pixel-to-
edge distances of the projected mesh vertices, which depend on the SDF and the offsets through the
marching-tets interpolation); colour gradients also move the surface points.

Outputs: the NeRF renderer's keys and conventions (rgb, embedding, opacity = soft coverage,
depth = camera z (0 empty), normal = world-space interpolated vertex normals (0 empty), as
(B,V,H,W,k) or (B,V,R,k) for a pixel batch), plus per-scene (B,) tensors read by the
``regulariser`` loss: ``reg_sdf_sign`` (DMTet's SDF sign term on the grid edges that cross the
surface), ``reg_deformation`` (mean squared normalised offset), ``reg_normal`` (1 - cos between
adjacent faces), ``reg_empty`` (pushes the grid centre inside and its boundary outside when a scene
has no surface or no outside, 0 otherwise), ``num_faces`` and ``empty`` (bool).
"""

from __future__ import annotations

from typing import Dict, List, Optional, Sequence, Tuple, Union

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from ..errors import ConfigError
from ..cameras import Cameras
from ..geometry.marching_tets import marching_tets
from ..geometry.tetgrid import grid_edges, tet_grid
from ..registry import register
from ..render.mesh.renderer import MeshRenderer
from ..render.mesh.shading import face_normals
from ..render.mesh.soft import edge_neighbors
from ..utils.images import background_color
from .nerf_renderer import CameraBatch, _per_batch, background_tensor

SDF_SOURCES = ("density", "sdf")
#: finest tet grid :meth:`DMTetRenderer.extract_mesh` builds (6·128³ = 12.6M tets, ~0.2 GB cached)
MAX_TET_RESOLUTION = 128
REG_KEYS = ("reg_sdf_sign", "reg_deformation", "reg_normal", "reg_empty")


class _Grid:
    """A cached tet grid: vertices, tets, unique edges, centre and boundary vertex ids, cell size."""

    def __init__(self, resolution: int, bound: float, device, dtype):
        verts, tets = tet_grid(resolution, bound, device=device, dtype=dtype)
        self.verts, self.tets, self.edges = verts, tets, grid_edges(resolution, device)
        self.resolution = int(resolution)
        self.cell = 2.0 * bound / resolution
        self.boundary = (verts.abs() > bound - 0.5 * self.cell).any(1).nonzero().squeeze(1)
        self.centre = (verts.norm(dim=1) < 1.5 * self.cell).nonzero().squeeze(1)


@register("volume_renderer", "dmtet")
class DMTetRenderer(nn.Module):
    """Args (paper in brackets; the rest are our choices):
        radius: the triplane cube's half-size [0.87] (kept for the lifts and the field).
        grid_resolution: tet-grid cells per axis in training; export_resolution: default for
            :meth:`extract_mesh` (paper isosurface resolution [256]).
        grid_bound: half-size of the grid cube (default ``radius``).
        sdf_source: ``density`` | ``sdf`` (see module doc); sdf_bias [-4.0].
        deformation_fraction: largest vertex offset as a fraction of a cell.
        background: 'white' | 'black' | [r, g, b]; soft_sigma: soft-silhouette width (pixels).
        empty_margin: the value the empty-shape regulariser pushes the centre above / boundary below.
    """

    def __init__(self, radius: float = 0.87, grid_resolution: int = 32, export_resolution: Optional[int] = None,
                 grid_bound: Optional[float] = None, sdf_source: str = "density", sdf_bias: float = -4.0,
                 deformation_fraction: float = 0.45, background: Union[str, Sequence[float]] = "white",
                 soft_sigma: float = 0.5, soft_silhouette: bool = True, empty_margin: float = 1.0,
                 normals: bool = True):
        super().__init__()
        if sdf_source not in SDF_SOURCES:
            raise ConfigError(f"dmtet sdf_source must be one of {SDF_SOURCES}, got {sdf_source!r}")
        if int(grid_resolution) < 2:
            raise ConfigError(f"dmtet grid_resolution must be >= 2, got {grid_resolution}")
        if not 0 <= float(deformation_fraction) < 0.5:
            raise ConfigError(f"dmtet deformation_fraction must be in [0, 0.5) (a vertex may not leave its cell), "
                             f"got {deformation_fraction}")
        self.radius, self.grid_resolution = float(radius), int(grid_resolution)
        self.export_resolution = int(export_resolution or grid_resolution)
        self.grid_bound = float(grid_bound if grid_bound is not None else radius)
        if not 0 < self.grid_bound <= self.radius:
            raise ConfigError(f"dmtet grid_bound must be in (0, radius={self.radius}], got {self.grid_bound}")
        self.sdf_source, self.sdf_bias = sdf_source, float(sdf_bias)
        self.deformation_fraction, self.empty_margin = float(deformation_fraction), float(empty_margin)
        self.background = background_color(background)
        self.normals = bool(normals)
        self.rasterizer = MeshRenderer(soft_sigma=soft_sigma, soft_silhouette=soft_silhouette, distort=False)
        self._grids: Dict[tuple, _Grid] = {}

    def grid(self, resolution: int, device, dtype) -> _Grid:
        key = (int(resolution), str(device), dtype)
        if key not in self._grids:
            self._grids[key] = _Grid(int(resolution), self.grid_bound, device, dtype)
        return self._grids[key]

    # -- geometry -------------------------------------------------------------------------------
    def grid_values(self, field: nn.Module, triplanes: Tensor, grid: _Grid):
        """Signed values s (B,N) (> 0 inside), deformed vertex positions (B,N,3), the band mask
        (B,N) and per scene the (T_b,4) tets that cross the surface, of ``grid``. The whole grid is evaluated without grad; only the band (the vertices
        of tets that cross the surface, plus the centre and boundary vertices the empty-shape term
        reads) is evaluated again with grad and gets an offset: marching tets and the
        regularisers read no other vertex, so the gradients are those of a full evaluation."""
        b = triplanes.shape[0]
        pts = grid.verts.unsqueeze(0).expand(b, -1, -1)
        with torch.no_grad():
            s0 = self._coarse_to_fine(field, triplanes, grid)
            occ = (s0[:, grid.tets] > 0).sum(-1)  # (B,T) inside corners per tet
            crossing = (occ > 0) & (occ < 4)
            band = torch.zeros_like(s0, dtype=torch.bool)
            cross_tets = [grid.tets[crossing[i]] for i in range(b)]
            for i in range(b):
                band[i, cross_tets[i].reshape(-1)] = True
            band[:, grid.centre] = True
            band[:, grid.boundary] = True
        idx, valid = masked_indices(band)
        heads = [self.sdf_source] + (["deformation"] if self.deformation_fraction > 0 else [])
        out = field(triplanes, _gather_points(pts, idx).to(triplanes.dtype), heads=heads)
        s = _scatter_valid(s0, idx, valid, out[self.sdf_source][..., 0].float() + self.sdf_bias)
        verts = pts.float()
        if "deformation" in out:
            scale = float(getattr(getattr(field, "field", field), "deformation_scale", 1.0)) or 1.0
            offset = self.deformation_fraction * grid.cell * out["deformation"].float() / scale * valid.unsqueeze(-1)
            verts = verts.scatter_add(1, idx.unsqueeze(-1).expand(-1, -1, 3), offset)
        return s, verts, band, cross_tets

    def _query_s(self, field: nn.Module, triplanes: Tensor, pts: Tensor) -> Tensor:
        """s (B,P) at points (B,P,3)."""
        return field(triplanes, pts.to(triplanes.dtype), heads=[self.sdf_source])[self.sdf_source][..., 0].float() \
            + self.sdf_bias

    def _coarse_to_fine(self, field: nn.Module, triplanes: Tensor, grid: _Grid) -> Tensor:
        """s (B,N) on every grid vertex, without grad: the vertices of every second lattice plane
        first; then every vertex of the coarse cells whose corners straddle 0 (and their
        neighbours); elsewhere the trilinear interpolation of the coarse values (same sign)."""
        b, r = triplanes.shape[0], grid.resolution
        pts = grid.verts.unsqueeze(0).expand(b, -1, -1)
        if r % 2 or r < 8:
            return self._query_s(field, triplanes, pts)
        n1 = r + 1
        lat = torch.arange(0, n1, 2, device=pts.device)
        cidx = (lat[:, None, None] * n1 * n1 + lat[None, :, None] * n1 + lat[None, None, :]).reshape(-1)
        c = lat.numel()
        sc = self._query_s(field, triplanes, pts[:, cidx]).view(b, 1, c, c, c)
        occ = (sc > 0).float()
        cells = F.max_pool3d(occ, 2, stride=1) > -F.max_pool3d(-occ, 2, stride=1)  # (B,1,c-1,c-1,c-1) straddling
        cells = F.max_pool3d(cells.float(), 3, stride=1, padding=1) > 0  # + neighbours
        fine = F.interpolate(cells.float(), scale_factor=2, mode="nearest")  # (B,1,r,r,r) per fine cell
        fine = F.max_pool3d(F.pad(fine, (1, 1, 1, 1, 1, 1)), 2, stride=1) > 0  # (B,1,n1,n1,n1) vertices
        s = F.interpolate(sc, size=(n1, n1, n1), mode="trilinear", align_corners=True).view(b, -1)
        idx, valid = masked_indices(fine.view(b, -1))
        if idx.shape[1]:
            s = _scatter_valid(s, idx, valid, self._query_s(field, triplanes, _gather_points(pts, idx)))
        return s

    def _regularisers(self, s: Tensor, verts: Tensor, band: Tensor, grid: _Grid, faces: List[Tensor],
                      mverts: List[Tensor]) -> Dict[str, Tensor]:
        """Per-scene (B,) regulariser values (see module doc); the offset penalty is averaged over
        the band vertices (the others have none)."""
        sign = []
        for i in range(s.shape[0]):
            with torch.no_grad():
                e = grid.edges[(s[i, grid.edges[:, 0]] > 0) != (s[i, grid.edges[:, 1]] > 0)]
            sa, sb = s[i, e[:, 0]], s[i, e[:, 1]]
            bce = (F.binary_cross_entropy_with_logits(sa, (sb > 0).float(), reduction="sum")
                   + F.binary_cross_entropy_with_logits(sb, (sa > 0).float(), reduction="sum"))
            sign.append(bce / max(e.shape[0], 1))
        sign = torch.stack(sign)
        offset = (verts - grid.verts.to(verts)) / max(self.deformation_fraction * grid.cell, 1e-12)
        deform = (offset.pow(2).sum(-1) * band).sum(1) / band.sum(1).clamp_min(1)
        normal = torch.stack([_normal_consistency(v, f) for v, f in zip(mverts, faces)])
        inside_any, outside_any = (s > 0).any(1), (s <= 0).any(1)
        degenerate = ~(inside_any & outside_any)
        m = self.empty_margin
        push = F.relu(m - s[:, grid.centre]).mean(1) + F.relu(m + s[:, grid.boundary]).mean(1)
        return {"reg_sdf_sign": sign, "reg_deformation": deform, "reg_normal": normal,
                "reg_empty": push * degenerate.to(push)}

    def meshes(self, field: nn.Module, triplanes: Tensor, resolution: Optional[int] = None):
        """Marching-tets meshes of every batch element: (list of (M,3) verts, list of (F,3) faces,
        s (B,N), deformed grid vertices (B,N,3), band mask (B,N), grid)."""
        grid = self.grid(resolution or self.grid_resolution, triplanes.device, torch.float32)
        s, verts, band, cross_tets = self.grid_values(field, triplanes, grid)
        mv, mf = [], []
        for i in range(s.shape[0]):  # only the crossing tets: the others yield no triangle
            res = marching_tets(verts[i], s[i], cross_tets[i])
            mv.append(res.verts)
            mf.append(res.faces)
        return mv, mf, s, verts, band, grid

    @torch.no_grad()
    def extract_mesh(self, field: nn.Module, triplanes: Tensor,
                     resolution: Optional[int] = None) -> List[Tuple[Tensor, Tensor]]:
        """One (verts (M,3), faces (F,3) long) mesh per batch element, in the model frame, at
        ``resolution`` cells per axis (default ``export_resolution``). Faces are outward-oriented.

        Up to :data:`MAX_TET_RESOLUTION` cells: marching tets on the deformed grid (the surface the
        training rendered). Finer (e.g. the paper's 256³): the same level set s = 0 by
        coarse-to-fine marching cubes (:func:`moremouse.geometry.extract.extract_isosurface`),
        without the vertex offsets (a finer lattice needs no sub-cell deformation); each batch
        element then queries the field for the whole batch, so extract one scene at a time."""
        res = int(resolution or self.export_resolution)
        if res <= MAX_TET_RESOLUTION:
            mv, mf, *_ = self.meshes(field, triplanes, res)
            return list(zip(mv, mf))
        from ..geometry.extract import extract_isosurface

        out = []
        for i in range(triplanes.shape[0]):
            def query(p: Tensor, i: int = i) -> Tensor:
                return self._query_s(field, triplanes, p.unsqueeze(0).expand(triplanes.shape[0], -1, -1))[i]

            v, f, _ = extract_isosurface(query, res + 1, level=0.0, bound=self.grid_bound, coarse=res // 4 + 1,
                                         device=triplanes.device)
            out.append((torch.from_numpy(v).to(triplanes.device), torch.from_numpy(f).to(triplanes.device)))
        return out

    # -- rendering ------------------------------------------------------------------------------
    def forward(self, field: nn.Module, triplanes: Tensor, cameras: CameraBatch, pixels: Optional[Tensor] = None,
                background: Optional[Sequence[float]] = None, normals: Optional[bool] = None) -> Dict[str, Tensor]:
        """Render V views of each of the B triplanes (see module doc for the outputs).

        Args:
            triplanes: (B,3,C,H,W); cameras: one ``Cameras`` of V views or B of them.
            pixels: None (whole images) or (V,R,2) / (B,V,R,2) pixel coordinates (OpenCV, pixel
                centres at +0.5): the whole image is rasterized and those pixels are returned.
        """
        b = triplanes.shape[0]
        cams = _per_batch(cameras, b)
        mv, mf, s, gverts, band, grid = self.meshes(field, triplanes)
        bg = background_tensor(background, self.background, torch.float32, triplanes.device)
        geo = [self._rasterize(mv[i], mf[i], cams[i].to(triplanes.device, torch.float32)) for i in range(b)]
        out = self._shade(field, triplanes, geo, bg)
        if pixels is not None:
            out = _gather_pixels(out, pixels, cams[0].width)
        out.update(self._regularisers(s, gverts, band, grid, mf, mv))
        out["num_faces"] = torch.tensor([f.shape[0] for f in mf], device=triplanes.device, dtype=torch.float32)
        out["empty"] = out["num_faces"] == 0
        return out

    def _rasterize(self, verts: Tensor, faces: Tensor, cams: Cameras) -> Dict[str, Tensor]:
        """Coverage, depth, normal and surface points (V,H,W,k) of one mesh in V cameras."""
        v, h, w = len(cams), cams.height, cams.width
        if faces.shape[0] == 0:
            z = verts.new_zeros(v, h, w, 1)
            return {"alpha": z + 0 * verts.sum(), "depth": z, "normal": z.expand(v, h, w, 3), "xyz": z.expand(v, h, w, 3)}
        r = self.rasterizer(verts, faces, cams, attributes={"xyz": verts})
        alpha = r["alpha"]
        xyz = r["xyz"] / alpha.clamp_min(1e-6)  # attributes come premultiplied by the coverage
        return {"alpha": alpha, "depth": r["depth"], "normal": r["normal"], "xyz": xyz}

    def _shade(self, field: nn.Module, triplanes: Tensor, geo: List[Dict[str, Tensor]], bg: Tensor) -> Dict[str, Tensor]:
        """Query colour + embedding at the covered pixels' surface points and composite."""
        b = len(geo)
        alpha = torch.stack([g["alpha"] for g in geo])  # (B,V,H,W,1)
        xyz = torch.stack([g["xyz"] for g in geo])
        idx, valid = masked_indices(alpha[..., 0].flatten(1) > 1e-4)  # covered pixels of each scene
        if idx.shape[1] == 0:  # nothing covered: one padding query keeps the field's output width known
            idx, valid = idx.new_zeros(b, 1), valid.new_zeros(b, 1)
        pts = _gather_points(xyz.reshape(b, -1, 3), idx)
        feats = field(triplanes, pts.to(triplanes.dtype), heads=["features"])["features"].float()
        c = feats.shape[-1]
        flat = alpha.new_zeros(b, alpha[..., 0].numel() // b, c)
        flat = flat.scatter(1, idx.unsqueeze(-1).expand(-1, -1, c), feats * valid.unsqueeze(-1))
        img = flat.view(*alpha.shape[:-1], c) * alpha
        out = {"rgb": img[..., :3] + (1 - alpha) * bg, "opacity": alpha,
               "depth": torch.stack([g["depth"] for g in geo]),
               "normal": torch.stack([g["normal"] for g in geo])}
        if c > 3:
            emb_bg = bg if c == 6 else bg.new_zeros(1)
            out["embedding"] = img[..., 3:] + (1 - alpha) * emb_bg
        return out


def masked_indices(mask: Tensor) -> Tuple[Tensor, Tensor]:
    """mask (B,N) bool -> idx (B,n) long: each row's True positions in order, padded (with
    positions of False entries) to the longest row's count n; valid (B,n) bool: not padding."""
    counts = mask.sum(1)
    n = int(counts.max()) if mask.numel() else 0
    idx = torch.argsort((~mask).to(torch.int8), dim=1, stable=True)[:, :n]
    return idx, torch.arange(n, device=mask.device)[None] < counts[:, None]


def _gather_points(pts: Tensor, idx: Tensor) -> Tensor:
    """pts (B,N,3), idx (B,n) -> (B,n,3)."""
    return torch.gather(pts, 1, idx.unsqueeze(-1).expand(-1, -1, pts.shape[-1]))


def _scatter_valid(values: Tensor, idx: Tensor, valid: Tensor, new: Tensor) -> Tensor:
    """``values`` (B,N) with ``new`` (B,n) written at ``idx`` where ``valid`` (padding keeps the old value)."""
    return values.scatter(1, idx, torch.where(valid, new, torch.gather(values, 1, idx)))


def _normal_consistency(verts: Tensor, faces: Tensor) -> Tensor:
    """Mean (1 - cos) between the normals of faces sharing an edge (0 for an empty mesh)."""
    if faces.shape[0] == 0:
        return verts.sum() * 0
    n = face_normals(verts[None], faces)[0]
    nb = edge_neighbors(faces)
    ok = nb >= 0
    f = torch.arange(faces.shape[0], device=faces.device).unsqueeze(1).expand_as(nb)
    cos = (n[f[ok]] * n[nb[ok]]).sum(-1)
    return (1 - cos).mean() if cos.numel() else verts.sum() * 0


def _gather_pixels(out: Dict[str, Tensor], pixels: Tensor, width: int) -> Dict[str, Tensor]:
    """(B,V,H,W,k) images -> (B,V,R,k) at the pixel coordinates (V,R,2) / (B,V,R,2)."""
    b, v = out["rgb"].shape[:2]
    if pixels.dim() == 3:
        pixels = pixels.unsqueeze(0).expand(b, -1, -1, -1)
    idx = (pixels[..., 1].floor().long() * width + pixels[..., 0].floor().long()).to(out["rgb"].device)  # (B,V,R)
    res = {}
    for k, x in out.items():
        flat = x.reshape(b, v, -1, x.shape[-1])
        res[k] = torch.gather(flat, 2, idx.unsqueeze(-1).expand(-1, -1, -1, x.shape[-1]))
    return res


__all__ = ["DMTetRenderer", "REG_KEYS"]
