"""Differentiable 3D Gaussian splatting: pure-torch tile rasteriser (CPU/CUDA) and a gsplat backend.

Importing this package registers the ``splatter`` key ``gaussians`` (Gaussians in, images out) and
the ``renderer`` key ``gaussians`` (a mesh splatted as one flat Gaussian per face, :mod:`.mesh_splat`)::

    s = build("splatter", "gaussians", backend="auto")
    out = s(means, quats_wxyz, scales, opacities, colors, cameras)   # out["colors"] (B,H,W,C)
    r = build("renderer", "gaussians")
    out = r(vertices, faces, cameras, texture=..., uvs=..., uv_faces=...)  # as the mesh renderer
"""

from .binning import bin_gaussians
from .composite import composite_tiles
from .gsplat_backend import gsplat_available, rasterize_gsplat
from .projection import Projected, covariance_3d, project_gaussians
from .rasterize import rasterize_torch
from .reference import rasterize_bruteforce
from .renderer import GaussianRenderer, resolve_backend
from .mesh_splat import MeshSplatRenderer

__all__ = ["GaussianRenderer", "MeshSplatRenderer", "Projected", "bin_gaussians", "composite_tiles", "covariance_3d",
           "gsplat_available", "project_gaussians", "rasterize_bruteforce",
           "rasterize_gsplat", "rasterize_torch", "resolve_backend"]
