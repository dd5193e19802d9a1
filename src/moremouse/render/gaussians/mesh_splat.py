"""``MeshSplatRenderer``: the mesh-renderer interface over Gaussian splatting (``renderer`` key ``gaussians``).

The dense-view mesh source (``data.generation.renderer.name=gaussians``), the capture renderer and
every other mesh user call ``renderer(vertices, faces, cameras, texture=..., attributes=...)``.
This adapter turns the mesh into one flat Gaussian per face (a disk at the face centroid, lying in
the face plane, with a radius from the face area) carrying the face's colour, normal and attribute
channels, splats them with :class:`~moremouse.render.gaussians.GaussianRenderer` (registry kind
``splatter``) and returns the mesh renderer's output fields. The surface is an approximation of the
triangles (soft, slightly blobby edges); disk size, thickness and opacity are our choices.
"""

from __future__ import annotations

from typing import Dict, Mapping, Optional, Sequence, Union

import torch
import torch.nn.functional as F
from torch import Tensor

from ...cameras import Cameras
from ...errors import ConfigError
from ...geometry.rotations import quat_z_to
from ...registry import register
from ..mesh.interp import sample_texture
from ..mesh.shading import face_normals, vertex_normals
from .renderer import GaussianRenderer

Color = Union[float, Sequence[float], Tensor]


def _face_colours(verts: Tensor, faces: Tensor, vertex_colors: Optional[Tensor], uvs: Optional[Tensor],
                  uv_faces: Optional[Tensor], texture: Optional[Tensor]) -> Tensor:
    nf = faces.shape[0]
    if texture is not None:
        if uvs is None or uv_faces is None:
            raise ValueError("texture needs uvs (T,2) and uv_faces (F,3)")
        if texture.dim() != 3:
            raise ValueError("the gaussians renderer takes one shared (H,W,C) texture")
        uv = uvs.to(verts)[uv_faces.to(faces.device)].mean(1)
        return sample_texture(texture.to(verts), uv)
    if vertex_colors is not None:
        return vertex_colors.to(verts)[faces].mean(1)
    return verts.new_ones(nf, 3)


@register("renderer", "gaussians")
class MeshSplatRenderer:
    """Render a triangle mesh as one flat Gaussian per face.

    Args:
        backend, tile_size, alpha_max, eps2d, max_entries: as :class:`GaussianRenderer` (eps2d: ours, 0.01
            px² rather than the splatter's 0.3, which grows a mouse silhouette by about a pixel all round).
        background: RGB (or scalar) composited behind ``rgb``.
        disk_scale: disk standard deviation / sqrt(face area) (ours: with 0.4 the procedural mouse at 128 px
            has no holes and a mask IoU of 0.95 with the mesh renderer's).
        thickness: disk thickness / disk radius.
        opacity: peak opacity of each disk.
    """

    def __init__(self, backend: str = "auto", tile_size: int = 16, alpha_max: float = 0.99, eps2d: float = 0.01,
                 max_entries: int = 1 << 22, background: Color = (0.0, 0.0, 0.0), disk_scale: float = 0.4,
                 thickness: float = 0.1, opacity: float = 0.95) -> None:
        if disk_scale <= 0 or thickness <= 0 or not 0 < opacity <= 1:
            raise ConfigError(f"gaussians renderer: need disk_scale > 0, thickness > 0 and 0 < opacity <= 1, got "
                              f"{disk_scale}, {thickness}, {opacity}")
        self.splatter = GaussianRenderer(backend, tile_size, alpha_max, eps2d, max_entries)
        self.background, self.disk_scale = background, float(disk_scale)
        self.thickness, self.opacity = float(thickness), float(opacity)

    def __call__(self, vertices: Tensor, faces: Tensor, cameras: Cameras, *, vertex_colors: Optional[Tensor] = None,
                 uvs: Optional[Tensor] = None, uv_faces: Optional[Tensor] = None, texture: Optional[Tensor] = None,
                 attributes: Optional[Mapping[str, Tensor]] = None, background: Optional[Color] = None
                 ) -> Dict[str, Tensor]:
        """As :meth:`moremouse.render.mesh.MeshRenderer.__call__`: ``rgb``, ``alpha``, ``mask`` (alpha > 0.5),
        ``depth`` (0 empty), ``normal`` (unit world-space, 0 empty) and every attribute premultiplied by
        alpha. A (N,V,3) mesh per camera (with per-camera colours / textures) is splatted camera by camera."""
        if vertices.dim() == 3:
            def pick(x: Optional[Tensor], dims: int, i: int) -> Optional[Tensor]:
                return x[i] if x is not None and x.dim() == dims else x

            outs = [self(vertices[i], faces, cameras[i:i + 1], vertex_colors=pick(vertex_colors, 3, i), uvs=uvs,
                         uv_faces=uv_faces, texture=pick(texture, 4, i), background=background,
                         attributes={k: pick(a, 3, i) for k, a in (attributes or {}).items()})
                    for i in range(vertices.shape[0])]
            return {k: torch.cat([o[k] for o in outs]) for k in outs[0]}
        if vertices.dim() != 2:
            raise ValueError(f"vertices must be (V,3) or (N,V,3), got {tuple(vertices.shape)}")
        verts = vertices.float()
        faces = faces.to(verts.device).long()
        tri = verts[faces]  # (F,3,3)
        fn = face_normals(verts[None], faces)[0]
        area = 0.5 * torch.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0], dim=-1).norm(dim=-1)
        sigma = self.disk_scale * area.clamp_min(1e-12).sqrt()
        scales = torch.stack([sigma, sigma, sigma * self.thickness], -1)
        smooth_n = F.normalize(vertex_normals(verts[None], faces)[0][faces].mean(1), dim=-1)
        names = list(attributes or {})
        chans = [_face_colours(verts, faces, vertex_colors, uvs, uv_faces, texture), smooth_n]
        chans += [attributes[k].to(verts)[faces].mean(1) for k in names]
        sizes = [c.shape[-1] for c in chans]
        out = self.splatter(tri.mean(1), quat_z_to(fn), scales, verts.new_full((faces.shape[0],), self.opacity),
                            torch.cat(chans, -1), cameras.to(verts.device))
        parts = out["colors"].split(sizes, dim=-1)  # premultiplied (no background given)
        alpha = out["alpha"]
        hit = (alpha > 0.5).to(alpha.dtype)
        bg = torch.as_tensor(self.background if background is None else background, dtype=alpha.dtype,
                             device=alpha.device).reshape(-1).expand(parts[0].shape[-1])
        res = {"rgb": parts[0] + (1 - alpha) * bg, "alpha": alpha, "mask": hit, "depth": out["depth"] * hit,
               "normal": F.normalize(parts[1], dim=-1) * hit}
        res.update({k: p for k, p in zip(names, parts[2:])})
        return res


__all__ = ["MeshSplatRenderer"]
