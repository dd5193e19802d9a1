"""Geometry regularisers of the explicit-mesh (DMTet) stage, registered as loss ``regulariser``.

Not in the paper's objective (which lists MSE, depth, smooth-L1, mask and LPIPS): DMTet needs them
to keep its surface clean and is trained with them in DMTet and InstantMesh. The renderer computes
each value per scene (``reg_*`` keys of its output, shape (B,)); this term averages one of them.
"""

from __future__ import annotations

from typing import Dict

from torch import Tensor, nn

from ..errors import ConfigError
from ..registry import register

KEYS = ("reg_sdf_sign", "reg_deformation", "reg_normal", "reg_empty")


@register("loss", "regulariser")
class Regulariser(nn.Module):
    """Mean over scenes of the renderer's per-scene value ``pred[key]`` (B,); ``key`` one of
    ``reg_sdf_sign`` (SDF sign agreement across the grid edges that cross the surface),
    ``reg_deformation`` (squared vertex offsets), ``reg_normal`` (1 - cos of adjacent face
    normals), ``reg_empty`` (pulls a scene without surface back to one)."""

    def __init__(self, key: str) -> None:
        super().__init__()
        if key not in KEYS:
            raise ConfigError(f"loss 'regulariser': key must be one of {KEYS}, got {key!r}")
        self.key = key

    def forward(self, pred: Dict[str, Tensor], target: Dict[str, Tensor]) -> Tensor:
        if self.key not in pred:
            raise ConfigError(f"loss 'regulariser' needs pred[{self.key!r}], which only the explicit-mesh renderer "
                             f"(volume_renderer dmtet) produces; pred has keys {sorted(pred)}")
        return pred[self.key].float().mean()


__all__ = ["Regulariser"]
