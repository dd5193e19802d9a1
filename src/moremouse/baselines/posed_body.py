"""The body model posed by the pose estimator, as a reconstruction method of its own (ours).

The estimator (:mod:`moremouse.pose`) reads the input image and gives Ψ_l (θ, bone lengths) and the
input camera's viewpoint in the animal's frame; the body posed with Ψ_l is rendered in the target
cameras with the dataset's texture and embedding colours, so its surface correspondence is exact
by construction. ``viewpoint``: ``estimate`` (default) puts the body in the canonical frame, as
the estimate says the camera sees it — nothing of the true pose is used; ``given`` turns it by the
difference between the estimated and the protocol's input-camera orientation, so that it lands
right in the given camera (an ORACLE on heading, for comparison with methods that use that camera).
"""

from __future__ import annotations

from typing import Any, Dict, Optional

import torch
from torch import Tensor

from ..cameras import Cameras
from ..errors import ConfigError
from ..registry import build_from_cfg, register
from .base import ReconstructionMethod, input_view_mask


@register("baseline", "posed_body")
class PosedBodyMethod(ReconstructionMethod):
    """Args:
        body: the dataset's body config; source / renderer: its scene-source and renderer configs.
        pose_estimator: a ``moremouse-train-pose`` checkpoint (None = the released one).
        viewpoint: ``estimate`` | ``given`` (see the module doc).
    """

    label = "posed body (pose estimator)"
    uses_image = True

    def __init__(self, body: Any, source: Optional[Dict[str, Any]] = None, renderer: Optional[Dict[str, Any]] = None,
                 pose_estimator: Optional[str] = None, viewpoint: str = "estimate", background: Any = 1.0) -> None:
        from .moremouse_method import load_estimator

        if viewpoint not in ("estimate", "given"):
            raise ConfigError(f"posed_body: viewpoint must be estimate or given, got {viewpoint!r}")
        body_model = build_from_cfg("body", body)
        src = dict(source or {"name": "mesh_body"})
        self.source = build_from_cfg("scene_source", src, body=body_model, poses=body_model.rest_params(1),
                                     renderer=build_from_cfg("renderer", renderer or {"name": "mesh"}))
        self.estimator = load_estimator(pose_estimator)
        if self.estimator.body.num_vertices != body_model.num_vertices:
            raise ConfigError(f"posed_body: the pose estimator was trained for a body with "
                              f"{self.estimator.body.num_vertices} vertices, the dataset's has {body_model.num_vertices}")
        self.viewpoint, self.background = viewpoint, background
        self.last_pose = None

    @torch.no_grad()
    def predict(self, input_rgb: Tensor, input_mask: Tensor, cameras: Cameras,
                input_camera: Optional[Cameras] = None) -> Dict[str, Tensor]:
        from ..pose.infer import estimate_pose

        pose = estimate_pose(self.estimator, input_rgb.float().cpu(), input_mask.float().cpu(), self.background)
        self.last_pose = pose
        verts = pose.vertices.float()
        if self.viewpoint == "given":
            input_view_mask("posed_body", "place the body in the given camera", input_mask, input_camera)
            M = input_camera.R[0].float().cpu().T @ pose.R.float()       # canonical -> the given camera's scene frame
            verts = verts @ M.T
        s, body = self.source, self.source.body
        cams = cameras.to("cpu")
        out = s.renderer(verts, body.faces, cams, uvs=body.uvs, uv_faces=body.uv_faces, texture=body.texture,
                         attributes={"embedding": s.embedding_colors}, background=s.background)
        alpha = out["alpha"].float()
        emb = out["embedding"].float() + (1 - alpha) * s.background.view(1, 1, 1, 3)
        return {"rgb": out["rgb"].float(), "mask": alpha, "embedding": emb,
                "mesh": {"vertices": verts, "faces": body.faces.detach().long().clone()}}


__all__ = ["PosedBodyMethod"]
