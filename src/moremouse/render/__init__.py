"""Renderers: the pure-PyTorch triangle mesh rasterizer (``renderer`` key ``mesh``) and Gaussian splatting
(``splatter`` key ``gaussians``; ``renderer`` key ``gaussians`` splats a mesh)."""

import importlib.util as _ilu

from . import mesh  # noqa: F401  (registers renderer "mesh")

if _ilu.find_spec(f"{__name__}.gaussians") is not None:  # written by another engineer; optional
    from . import gaussians  # noqa: F401
