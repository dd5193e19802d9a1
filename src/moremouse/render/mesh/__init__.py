"""Pure-PyTorch differentiable triangle mesh renderer (registered as renderer ``mesh``)."""

from .interp import interpolate, perspective_correct, sample_texture, screen_barycentrics
from .raster import Fragments, rasterize
from .renderer import MeshRenderer
from .shading import face_normals, vertex_normals
from .silhouette import is_closed, silhouette_masks
from .soft import soft_coverage

__all__ = ["Fragments", "MeshRenderer", "face_normals", "interpolate", "perspective_correct", "rasterize",
           "sample_texture", "screen_barycentrics", "soft_coverage", "vertex_normals", "is_closed",
           "silhouette_masks"]
