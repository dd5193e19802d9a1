"""A trained AGAM avatar as a dense-view scene source (``scene_source`` key ``agam``).

``moremouse-render scene_source=agam data.generation.source.ckpt=RUN/checkpoints/last.ckpt`` (or
``data.generation.source.name=agam +data.generation.source.ckpt=...``) renders the dense-view
dataset from the avatar instead of the textured mesh: same planner, shards, index, resume and
Lightning-predict path (:mod:`moremouse.data.generate`). Each frame is the dataset's pose prior over
the dataset's body, which must be the body the avatar was trained on (key and vertex count are
checked). As :class:`~moremouse.data.sources.MeshBodySource`: Ψ_g is dropped, the scene is centred
on the posed mesh (``center``) and scaled by ``mm_to_unit``; embedding images splat each Gaussian's
embedding colour (the body's per-vertex embedding colours with ``color_mapping``, interpolated at
the Gaussian's face barycentrics), mask = accumulated opacity, depth = expected camera z where the
opacity exceeds 0.5 (0 elsewhere, like the mesh splatter), normal = each Gaussian's surfel axis
(rotated +z) splatted and normalised.

The dataset hash covers the checkpoint's sha256 (``ckpt_sha256``, filled in by
`moremouse.data.generate.resolve_generation`), so another avatar never reuses a dataset.
"""

from __future__ import annotations

from typing import Dict, Optional

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from ..body.base import BodyModel, PoseParams
from ..cameras import PAPER_MM_TO_UNIT, Cameras
from ..data.sources import COLOR_MAPPINGS, centre_vertices
from ..data.generate import file_sha256
from ..errors import ConfigError
from ..registry import register
from ..utils.images import BackgroundSpec, background_color


def _body_key(cfg_or_body) -> str:
    if isinstance(cfg_or_body, dict):
        return str(cfg_or_body.get("name"))
    return type(cfg_or_body).__name__


def check_same_body(avatar_body: BodyModel, avatar_body_cfg: dict, body: BodyModel, ckpt: str) -> None:
    """Refuse (one line) a dataset body other than the avatar's (class, vertex, joint and face counts, rest mesh
    within 0.01 mm)."""
    same = (type(avatar_body) is type(body) and avatar_body.num_vertices == body.num_vertices
            and avatar_body.num_joints == body.num_joints
            and tuple(avatar_body.faces.shape) == tuple(body.faces.shape))
    if same:
        gap = float((avatar_body.rest_vertices.cpu() - body.rest_vertices.cpu()).abs().max())
        if gap > 0.01:
            raise ConfigError(f"the avatar {ckpt} was trained on body {_body_key(avatar_body_cfg)!r} with another rest "
                              f"mesh than the dataset's (same {body.num_vertices} vertices, up to {gap:.2f} mm apart): "
                              "render with the avatar's body config")
        return
    raise ConfigError(
        f"the avatar {ckpt} was trained on body {_body_key(avatar_body_cfg)!r} ({avatar_body.num_vertices} "
        f"vertices, {avatar_body.num_joints} joints) but the dataset's body is {_body_key(body)} "
        f"({body.num_vertices} vertices, {body.num_joints} joints): render with the avatar's body config")


@register("scene_source", "agam")
class AvatarSource(nn.Module):
    """Dense-view scenes rendered by a trained AGAM avatar.

    Args:
        body: the dataset's :class:`BodyModel` (must match the avatar's).
        poses: PoseParams with T frames (the dataset's pose prior over ``body``).
        renderer: the dataset's mesh renderer; unused (the avatar splats its own Gaussians), accepted
            because every source is built with it.
        ckpt: path of an ``agam`` training checkpoint (``RUN/checkpoints/last.ckpt``).
        ckpt_sha256: the checkpoint's sha256 recorded with the dataset; refused when the file differs.
        background, center, mm_to_unit, color_mapping: as :class:`~moremouse.data.sources.MeshBodySource`.
        views_per_call: views splatted per call (ours: bounds the torch splatter's memory at 800²).
    """

    def __init__(self, body: BodyModel, poses: PoseParams, renderer=None, ckpt: Optional[str] = None,
                 ckpt_sha256: Optional[str] = None, background: BackgroundSpec = "white", center: str = "origin",
                 mm_to_unit: float = PAPER_MM_TO_UNIT, color_mapping: str = "remapped",
                 views_per_call: int = 8) -> None:
        super().__init__()
        from .system import load_avatar

        centre_vertices(torch.zeros(1, 3), center)  # validate early
        if color_mapping not in COLOR_MAPPINGS:
            raise ConfigError(f"data.generation.source.color_mapping must be one of {', '.join(COLOR_MAPPINGS)}, "
                              f"got {color_mapping!r}")
        if not ckpt:
            raise ConfigError("data.generation.source.ckpt must name a trained AGAM checkpoint "
                              "(e.g. RUN/checkpoints/last.ckpt of moremouse-train experiment=agam)")
        if int(views_per_call) < 1:
            raise ConfigError(f"data.generation.source.views_per_call must be >= 1, got {views_per_call}")
        digest = file_sha256(ckpt)
        if ckpt_sha256 is not None and str(ckpt_sha256) != digest:
            raise ConfigError(f"avatar checkpoint {ckpt} changed: sha256 {digest[:12]}… but the dataset was made "
                              f"with {str(ckpt_sha256)[:12]}…; render a new dataset (another data.root)")
        self.avatar = load_avatar(ckpt)
        check_same_body(self.avatar.body, self.avatar.body_cfg, body, str(ckpt))
        self.body, self.poses = body, poses
        self.center, self.mm_to_unit, self.views_per_call = center, float(mm_to_unit), int(views_per_call)
        self.register_buffer("background", torch.tensor(background_color(background)), persistent=False)
        from ..embedding import vertex_embedding_colors

        vc = vertex_embedding_colors(body, **COLOR_MAPPINGS[color_mapping]).float().cpu()
        lay = self.avatar.layout
        corners = body.faces.cpu()[lay.face_id.cpu()]  # (N,3) vertex ids of each Gaussian's face
        emb = torch.einsum("nk,nkc->nc", lay.bary.float().cpu(), vc[corners])
        self.register_buffer("embedding_colors", emb, persistent=False)  # (N,3) per-Gaussian

    @property
    def num_frames(self) -> int:
        return self.poses.batch_size

    @property
    def num_gaussians(self) -> int:
        return self.avatar.num_gaussians

    def scene_gaussians(self, frame_index: int) -> Dict[str, Tensor]:
        """Gaussians of one frame in scene units (Ψ_g = 0, centred on the posed mesh, mm · mm_to_unit):
        means (N,3), quats (N,4) wxyz, scales (N,3), opacities (N,), colors (N,3)."""
        if not 0 <= frame_index < self.num_frames:
            raise ValueError(f"frame {frame_index} outside the pose sequence of {self.num_frames} frames")
        dev = self.background.device
        params = self.poses[int(frame_index)].local().to(dev)
        with torch.no_grad():
            verts = self.body(params).vertices[0]
            g = self.avatar(params)
        shift = verts - centre_vertices(verts, self.center)  # (V,3): zero for "origin", the centroid otherwise
        k = self.mm_to_unit
        return {"means": (g["means"][0] - shift[:1]) * k, "quats": g["quats"][0], "scales": g["scales"][0] * k,
                "opacities": g["opacities"][0], "colors": g["colors"][0]}

    @torch.no_grad()
    def render_scene(self, frame_index: int, cameras: Cameras) -> Dict[str, Tensor]:
        """{rgb, mask, depth, normal, embedding}: (N,H,W,C) float32 on the CPU (C = 3, 1, 1, 3, 3)."""
        from ..geometry.rotations import quat_to_matrix

        g = self.scene_gaussians(frame_index)
        normals = quat_to_matrix(g["quats"])[..., :, 2]  # (N,3) surfel axis
        feats = torch.cat([g["colors"], self.embedding_colors.to(g["colors"]), normals], -1)
        cams = cameras.to(self.background.device)
        outs = []
        for i in range(0, len(cams), self.views_per_call):
            outs.append(self.avatar.splatter(g["means"], g["quats"], g["scales"], g["opacities"], feats,
                                             cams[i:i + self.views_per_call]))
        colors = torch.cat([o["colors"] for o in outs]).float()  # premultiplied, no background
        alpha = torch.cat([o["alpha"] for o in outs]).float()
        depth = torch.cat([o["depth"] for o in outs]).float()
        hit = (alpha > 0.5).float()
        bg = self.background.view(1, 1, 1, 3)
        res = {"rgb": colors[..., :3] + (1 - alpha) * bg, "mask": alpha.clamp(0, 1), "depth": depth * hit,
               "normal": F.normalize(colors[..., 6:9], dim=-1) * hit,
               "embedding": colors[..., 3:6] + (1 - alpha) * bg}
        return {k: (v.clamp(-1, 1) if k == "normal" else v if k == "depth" else v.clamp(0, 1)).cpu()
                for k, v in res.items()}


__all__ = ["AvatarSource", "check_same_body"]
