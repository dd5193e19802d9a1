"""Trivial reference: the rest-pose template mouse, rendered in every evaluation view.

It ignores the input image, so any method that reads the image should beat it."""

from __future__ import annotations

from typing import Any, Dict, Optional

import torch
from torch import Tensor

from ..cameras import Cameras
from ..registry import build_from_cfg, register
from .base import ReconstructionMethod


@register("baseline", "template")
class TemplateBaseline(ReconstructionMethod):
    """Rest-pose body-model template rendered with its texture (no image input used).

    Args:
        body: body-model config ``{name, ...}`` (the dataset's body, so scale and texture match).
        source: the dataset's scene-source config (background, centring), reused as-is.
        renderer: mesh-renderer config.
    """

    label = "template (rest pose)"
    uses_image = False

    def __init__(self, body: Any, source: Optional[Dict[str, Any]] = None,
                 renderer: Optional[Dict[str, Any]] = None) -> None:
        body_model = build_from_cfg("body", body)
        src = dict(source or {"name": "mesh_body"})
        self.source = build_from_cfg("scene_source", src, body=body_model, poses=body_model.rest_params(1),
                                     renderer=build_from_cfg("renderer", renderer or {"name": "mesh"}))

    @torch.no_grad()
    def predict(self, input_rgb: Tensor, input_mask: Tensor, cameras: Cameras,
                input_camera: Optional[Cameras] = None) -> Dict[str, Tensor]:
        out = self.source.render_scene(0, cameras)
        return {"rgb": out["rgb"], "mask": out["mask"], "embedding": out["embedding"]}
