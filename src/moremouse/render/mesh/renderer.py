"""``MeshRenderer``: registered renderer ``mesh`` (hard z-buffer + differentiable shading + soft AA)."""

from __future__ import annotations

from typing import Dict, Mapping, Optional, Sequence, Union

import torch
from torch import Tensor

from ...errors import ConfigError
from ...cameras import Cameras
from ...registry import register
from .interp import batch_attribute, interpolate, sample_texture, scatter_image, visible_samples
from .project import batch_vertices, check_faces, face_valid, flat_faces, project_to_screen
from .raster import rasterize
from .shading import face_normals, vertex_normals
from .soft import soft_coverage

Color = Union[float, Sequence[float], Tensor]


def _background(bg: Color, c: int, ref: Tensor) -> Tensor:
    t = torch.as_tensor(bg, dtype=ref.dtype, device=ref.device).reshape(-1)
    if t.numel() == 1:
        t = t.expand(c)
    if t.numel() != c:
        raise ConfigError(f"background must be a scalar or {c} values, got {t.numel()}")
    return t


@register("renderer", "mesh")
class MeshRenderer:
    """Pure-PyTorch differentiable triangle mesh renderer (CPU and CUDA, no extension).

    Args:
        tile_size: binning tile edge (pixels) of the hard pass.
        soft_sigma: width (pixels) of the soft silhouette falloff.
        soft_silhouette: soft alpha (and antialiased colour) at silhouette edges; else alpha = mask.
        background: RGB (or scalar) composited behind ``rgb``.
        faces_per_chunk: (face, tile) pairs rasterized at once (memory bound).
        distort: apply the cameras' lens distortion to vertices.
        pixel_center: pixel (i, j) is sampled at (j + c, i + c); 0.5 matches :meth:`Cameras.pixel_rays`.
    """

    def __init__(self, tile_size: int = 8, soft_sigma: float = 0.5, soft_silhouette: bool = True,
                 background: Color = (0.0, 0.0, 0.0), faces_per_chunk: int = 8192, distort: bool = True,
                 pixel_center: float = 0.5) -> None:
        if soft_sigma <= 0:
            raise ConfigError(f"soft_sigma must be > 0 pixels, got {soft_sigma}")
        self.tile_size, self.soft_sigma, self.soft_silhouette = int(tile_size), float(soft_sigma), bool(soft_silhouette)
        self.background, self.faces_per_chunk = background, int(faces_per_chunk)
        self.distort, self.pixel_center = bool(distort), float(pixel_center)

    def __call__(self, vertices: Tensor, faces: Tensor, cameras: Cameras, *, vertex_colors: Optional[Tensor] = None,
                 uvs: Optional[Tensor] = None, uv_faces: Optional[Tensor] = None, texture: Optional[Tensor] = None,
                 attributes: Optional[Mapping[str, Tensor]] = None, background: Optional[Color] = None
                 ) -> Dict[str, Tensor]:
        """Render N views.

        Args:
            vertices: (V,3) mesh shared by all cameras or (N,V,3) one mesh per camera (world units).
            faces: (F,3) long.
            cameras: N cameras of one image size H×W.
            vertex_colors: (V,C) / (N,V,C) colours (used when no texture is given).
            uvs, uv_faces, texture: (T,2) UVs, (F,3) UV indices, (H_t,W_t,C) or (N,H_t,W_t,C) texture, v up.
            attributes: name -> (V,C) / (N,V,C) extra channels (e.g. geodesic embedding colours).
            background: overrides the constructor's background colour.
        Returns:
            dict with ``rgb`` (N,H,W,C) composited over the background; ``alpha`` (N,H,W,1) (soft when
            enabled); ``mask`` (N,H,W,1) hard; ``depth`` (N,H,W,1) camera z (0 empty); ``normal`` and
            ``face_normal`` (N,H,W,3) unit **world-space** normals (0 empty); ``face_id`` (N,H,W) long
            (-1 empty); ``bary`` (N,H,W,3); and every attribute name -> (N,H,W,C) premultiplied by alpha.
            With no colours/texture, rgb is white (a silhouette).
        """
        n = len(cameras)
        verts = batch_vertices(vertices, n)
        v = verts.shape[1]
        faces = check_faces(faces.to(verts.device), v)
        xy, z = project_to_screen(verts, cameras, self.distort)
        h, w, pc = cameras.height, cameras.width, self.pixel_center
        frag = rasterize(xy, z, faces, h, w, tile_size=self.tile_size, faces_per_chunk=self.faces_per_chunk,
                         near=cameras.near, far=cameras.far, pixel_center=pc)
        gfaces = flat_faces(faces, n, v)
        nf = faces.shape[0]
        cam_off = torch.arange(n, device=faces.device)[:, None, None] * nf
        gbuf = torch.where(frag.face_id >= 0, frag.face_id + cam_off, frag.face_id)
        vis, g, bary, depth = visible_samples(xy, z, gfaces, gbuf, pc)

        if self.soft_silhouette:
            with torch.no_grad():
                fok = face_valid(z.reshape(-1)[gfaces], cameras.near, cameras.far) \
                    & torch.isfinite(xy.reshape(-1, 2)[gfaces]).all(-1).all(-1)
            sc = soft_coverage(xy, z, gfaces, gbuf, self.soft_sigma, pc, fok)
            alpha = sc.alpha
            all_vis = vis | sc.out_vis  # shading samples: covered pixels + outside AA band
            pix_lin = torch.cat([vis.reshape(-1).nonzero().squeeze(1), sc.out_vis.reshape(-1).nonzero().squeeze(1)])
            perm = torch.argsort(pix_lin)  # row-major order of all_vis
            sg, sbary = torch.cat([g, sc.out_g])[perm], torch.cat([bary, sc.out_bary])[perm]
        else:
            alpha, all_vis, sg, sbary = vis.to(xy.dtype), vis, g, bary
        a4 = alpha.unsqueeze(-1)
        cam = sg // max(nf, 1)
        sv = gfaces[sg]  # (S,3) flat vertex ids of shading samples

        def shade(attr: Tensor, name: str) -> Tensor:
            return scatter_image(interpolate(batch_attribute(attr, n, v, name), sv, sbary), all_vis)

        if texture is not None:
            if uvs is None or uv_faces is None:
                raise ValueError("texture needs uvs (T,2) and uv_faces (F,3)")
            uv_faces = check_faces(uv_faces.to(faces.device), uvs.shape[0])
            if uv_faces.shape[0] != nf:
                raise ValueError(f"uv_faces has {uv_faces.shape[0]} rows, faces has {nf}")
            uv = interpolate(uvs, uv_faces[sg % nf], sbary)
            color = scatter_image(sample_texture(texture, uv, cam), all_vis)
        elif vertex_colors is not None:
            color = shade(vertex_colors, "vertex_colors")
        else:
            color = scatter_image(xy.new_ones(sg.shape[0], 3), all_vis)
        bg = _background(self.background if background is None else background, color.shape[-1], color)
        out: Dict[str, Tensor] = {"rgb": color * a4 + bg * (1 - a4), "alpha": a4}

        mask = vis.unsqueeze(-1)
        out["mask"] = mask.to(xy.dtype)
        out["depth"] = scatter_image(depth[:, None], vis)
        vn = vertex_normals(verts, faces).reshape(n * v, 3)
        out["normal"] = scatter_image(torch.nn.functional.normalize(interpolate(vn, gfaces[g], bary), dim=-1), vis)
        out["face_normal"] = scatter_image(face_normals(verts, faces).reshape(n * nf, 3)[g], vis)
        out["face_id"] = frag.face_id
        out["bary"] = scatter_image(bary, vis)
        for name, attr in (attributes or {}).items():
            if name in out:
                raise ValueError(f"attribute name {name!r} clashes with a built-in output")
            out[name] = shade(attr, name) * a4
        return out
