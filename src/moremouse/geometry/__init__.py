"""Geometry for DMTet and mesh export: conforming tet grids, differentiable marching tetrahedra,
coarse-to-fine isosurface extraction from scalar fields."""

from .extract import chamfer_distance, extract_isosurface
from .marching_tets import MarchingTetsResult, marching_tets
from .tetgrid import grid_edges, tet_edges, tet_grid, tet_volumes, unit_tet_grid

__all__ = ["MarchingTetsResult", "chamfer_distance", "extract_isosurface", "grid_edges", "marching_tets",
           "tet_edges", "tet_grid", "tet_volumes", "unit_tet_grid"]
