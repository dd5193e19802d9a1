"""Scene sources: what the dense-view dataset renders.

A scene source turns ``(frame_index, cameras)`` into per-view images; anything registered under
kind ``scene_source`` with ``render_scene(frame_index, cameras) -> {field: (N,H,W,C) tensor}``
(fields as in :data:`moremouse.data.codec.FIELDS`) can feed the generator (the Gaussian avatar
registers another one).
"""

from __future__ import annotations

from typing import Dict, Optional

import torch
from torch import Tensor, nn

from ..errors import ConfigError
from ..body.base import BodyModel, PoseParams
from ..cameras import PAPER_MM_TO_UNIT, Cameras
from ..registry import register
from ..utils.images import BackgroundSpec, background_color

#: embedding colour mappings (``data.generation.source.color_mapping``): options of
#: :func:`moremouse.embedding.embedding_to_colors`
COLOR_MAPPINGS = {
    # ours: hue in [0, 0.8] so snout and tail tip do not wrap to the same red, saturation >= 0.25 so
    # no vertex is white (invisible on the white background)
    "remapped": {"hue_range": (0.0, 0.8), "saturation_range": (0.25, 1.0)},
    # the paper's H = PCA1(E), S = PCA2(E), V = 1, each over the full [0, 1]
    "paper": {"hue_range": (0.0, 1.0), "saturation_range": (0.0, 1.0)},
}


def centre_vertices(vertices: Tensor, center: str) -> Tensor:
    """(V,3) -> (V,3). ``"origin"``: keep the body model's own origin at the world origin (paper:
    "the origin of its internally driven mesh model"); ``"centroid"``: subtract the vertex mean."""
    if center == "origin":
        return vertices
    if center == "centroid":
        return vertices - vertices.mean(0, keepdim=True)
    raise ConfigError(f"center must be 'origin' or 'centroid', got {center!r}")


@register("scene_source", "mesh_body")
class MeshBodySource(nn.Module):
    """One posed, textured mouse mesh at the world origin, rendered with the mesh renderer.

    Ψ_g is reset (``PoseParams.local()``), the posed vertices (mm) are centred per ``center`` and
    scaled by ``mm_to_unit`` (1/180: the mouse fits in the unit sphere).

    Args:
        body: a :class:`BodyModel`.
        poses: PoseParams with T frames (the pose sequence).
        renderer: the mesh renderer callable (``build("renderer", "mesh")``).
        embedding_colors: (V,3) geodesic-embedding colours in [0,1]; default computed with
            :func:`moremouse.embedding.vertex_embedding_colors` and ``color_mapping``.
        color_mapping: ``remapped`` (ours, the default) or ``paper`` (:data:`COLOR_MAPPINGS`).
    """

    def __init__(self, body: BodyModel, poses: PoseParams, renderer, background: BackgroundSpec = "white",
                 center: str = "origin", mm_to_unit: float = PAPER_MM_TO_UNIT,
                 embedding_colors: Optional[Tensor] = None, color_mapping: str = "remapped") -> None:
        super().__init__()
        centre_vertices(torch.zeros(1, 3), center)  # validate early
        if color_mapping not in COLOR_MAPPINGS:
            raise ConfigError(f"data.generation.source.color_mapping must be one of {', '.join(COLOR_MAPPINGS)}, "
                              f"got {color_mapping!r}")
        self.body, self.poses, self.renderer = body, poses, renderer
        self.center, self.mm_to_unit = center, float(mm_to_unit)
        self.register_buffer("background", torch.tensor(background_color(background)), persistent=False)
        if embedding_colors is None:
            from ..embedding import vertex_embedding_colors

            embedding_colors = vertex_embedding_colors(body, **COLOR_MAPPINGS[color_mapping])
        emb = torch.as_tensor(embedding_colors, dtype=torch.float32)
        if emb.shape != (body.num_vertices, 3):
            raise ValueError(f"embedding colours must be (V,3) = ({body.num_vertices},3), got {tuple(emb.shape)}")
        self.register_buffer("embedding_colors", emb, persistent=False)

    @property
    def num_frames(self) -> int:
        return self.poses.batch_size

    def scene_vertices(self, frame_index: int) -> Tensor:
        """(V,3) vertices of one frame in scene units (Ψ_g = 0, centred, mm / 180)."""
        if not 0 <= frame_index < self.num_frames:
            raise ValueError(f"frame {frame_index} outside the pose sequence of {self.num_frames} frames")
        params = self.poses[int(frame_index)].local().to(self.background.device)
        with torch.no_grad():
            verts = self.body(params).vertices[0]
        return centre_vertices(verts, self.center) * self.mm_to_unit

    @torch.no_grad()
    def render_scene(self, frame_index: int, cameras: Cameras) -> Dict[str, Tensor]:
        """{rgb, mask, depth, normal, embedding}: (N,H,W,C) float32 on the CPU.

        mask = the renderer's (soft, antialiased) alpha; depth = camera z (0 = background);
        normal = unit world-space normal (0 = background); embedding composited like rgb."""
        dev = self.background.device
        body = self.body
        out = self.renderer(self.scene_vertices(frame_index), body.faces, cameras.to(dev), uvs=body.uvs,
                            uv_faces=body.uv_faces, texture=body.texture,
                            attributes={"embedding": self.embedding_colors}, background=self.background)
        alpha = out["alpha"].float()
        bg = self.background.view(1, 1, 1, 3)
        # attributes come premultiplied by alpha with no background: composite them like the RGB
        emb = out["embedding"].float() + (1 - alpha) * bg
        res = {"rgb": out["rgb"].float(), "mask": alpha, "depth": out["depth"].float(),
               "normal": out["normal"].float(), "embedding": emb}
        return {k: v.clamp(-1, 1).cpu() if k == "normal" else v.cpu() for k, v in res.items()}
