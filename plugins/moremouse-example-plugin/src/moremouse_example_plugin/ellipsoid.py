"""A shape-prior-only baseline: a mouse-sized ellipsoid at the origin, coloured with the mean
foreground colour of the input image. It shows how a third-party method plugs into
``moremouse-eval`` (``methods.ellipsoid={name: ellipsoid}``)."""

from __future__ import annotations

from typing import Dict, Sequence

import torch
from torch import Tensor

from moremouse.baselines import ReconstructionMethod


class EllipsoidBaseline(ReconstructionMethod):
    """Ellipsoid with semi-axes ``axes`` (scene units: mm / 180; default ≈ a 9 cm × 3.6 cm × 3 cm
    mouse body, long axis along y like the body models) rendered by moremouse's mesh renderer."""

    label = "ellipsoid (plug-in)"
    uses_image = True  # the colour comes from the input image

    def __init__(self, axes: Sequence[float] = (0.1, 0.25, 0.085), subdivisions: int = 3,
                 background: Sequence[float] = (1.0, 1.0, 1.0)) -> None:
        import trimesh

        from moremouse.registry import build

        if len(axes) != 3 or min(axes) <= 0:
            raise ValueError(f"ellipsoid axes must be three positive lengths, got {list(axes)}")
        sphere = trimesh.creation.icosphere(subdivisions=subdivisions)
        self.vertices = torch.tensor(sphere.vertices, dtype=torch.float32) * torch.tensor(axes, dtype=torch.float32)
        self.faces = torch.tensor(sphere.faces, dtype=torch.long)
        self.background = torch.tensor(background, dtype=torch.float32)
        self.renderer = build("renderer", "mesh")

    @torch.no_grad()
    def predict(self, input_rgb: Tensor, input_mask: Tensor, cameras, input_camera=None) -> Dict[str, Tensor]:
        m = (input_mask[..., 0] > 0.5)
        colour = input_rgb[m].mean(0) if m.any() else torch.full((3,), 0.1)
        colours = colour.expand(self.vertices.shape[0], 3)
        out = self.renderer(self.vertices, self.faces, cameras, vertex_colors=colours, background=self.background)
        return {"rgb": out["rgb"], "mask": out["alpha"]}
