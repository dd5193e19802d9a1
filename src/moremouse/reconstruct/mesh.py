"""Mesh of a reconstruction: DMTet's mesh when the checkpoint's renderer has one, otherwise marching
cubes on the NeRF density; vertex colours from the field; OBJ / PLY / GLB export with trimesh.

Density level: the NeRF renderer's σ = activation(raw + density_bias); the surface is the set
σ = ``level`` (default 10 per scene unit: a slab of 0.07 units, 12.5 mm, of that density absorbs half
of the light), queried only inside the renderer's sampling sphere (σ = 0 outside it: the network is
never asked about the corners of the cube, which training never sees).

Vertex attributes: the ``features`` head at each vertex, RGB = its first 3 channels, the geodesic
embedding colours = the remaining E (none when E = 0). Files (every one written atomically):

* ``mesh.obj``: vertex RGB (``v x y z r g b``);
* ``mesh.ply``: binary, vertex RGB (uchar red/green/blue) and float properties ``embedding_0..E-1``;
* ``mesh.glb``: COLOR_0 = RGB, custom float attribute ``_EMBEDDING`` (VEC3 when E = 3); the vertex
  data are the scene frame (z up) like the other files, and the scene node carries the rotation
  z-up -> glTF's y-up so that viewers show the animal upright.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Dict, Optional, Tuple

import numpy as np
import torch
from torch import Tensor

from ..utils.paths import atomic_path

#: z-up (scene) to y-up (glTF): (x, y, z) -> (x, z, -y)
Z_UP_TO_Y_UP = np.array([[1, 0, 0, 0], [0, 0, 1, 0], [0, -1, 0, 0], [0, 0, 0, 1]], dtype=np.float64)


@dataclass
class MeshConfig:
    """``mesh`` node of ``configs/reconstruct.yaml``."""

    resolution: int = 128  # marching-cubes lattice per axis (the paper extracts at 256)
    coarse: Optional[int] = 48  # coarse-to-fine pre-pass lattice (null = query every fine sample)
    level: float = 10.0  # density (σ) of the surface
    bound: Optional[float] = None  # half-size of the cube; null = the renderer's sampling radius
    chunk: int = 65536  # points per field call
    dmtet_resolution: Optional[int] = None  # DMTet checkpoints: tet grid resolution (null = the renderer's)

    def __post_init__(self) -> None:
        from dataclasses import asdict

        from ..utils.config_checks import check_config

        check_config({"mesh": asdict(self)}, ["reconstruct"])  # ranges (NaN included): moremouse.utils.config_checks


@dataclass
class Mesh:
    """verts (M,3) float32 and faces (F,3) int64 in the scene frame; rgb (M,3), embedding (M,E)
    float32 in [0,1] (embedding None when E = 0); method and extraction stats."""

    verts: np.ndarray
    faces: np.ndarray
    rgb: np.ndarray
    embedding: Optional[np.ndarray]
    method: str
    stats: Dict[str, Any]


def density_query(net: Any, field: Callable, triplanes: Tensor, radius: float) -> Callable[[Tensor], Tensor]:
    """points (N,3) in the model frame -> σ (N,) of batch element 0, 0 outside the ``radius`` sphere."""
    r = net.renderer

    def query(points: Tensor) -> Tensor:
        raw = field(triplanes[:1], points[None].to(triplanes.dtype), heads=["density"])["density"][0, :, 0]
        sigma = r.activation(raw + r.density_bias)
        return torch.where(points.norm(dim=-1) <= radius, sigma, torch.zeros_like(sigma))

    return query


def vertex_features(field: Callable, triplanes: Tensor, verts: Tensor, chunk: int = 65536) -> Tensor:
    """(M, 3+E) features head (sigmoid, in [0,1]) at model-frame vertices (M,3) of batch element 0."""
    out = [field(triplanes[:1], verts[None, s:s + chunk].to(triplanes), heads=["features"])["features"][0]
           for s in range(0, verts.shape[0], chunk)]
    return torch.cat(out).float() if out else verts.new_zeros(0, 3)


def model_to_scene(verts: Tensor, frame: str, input_R: Optional[Tensor]) -> Tensor:
    """Model-frame (M,3) -> scene frame: an ``input_view`` model's X_model = R_in · X_scene."""
    if frame != "input_view":
        return verts
    return verts @ input_R.reshape(3, 3).to(verts)  # X_scene = R_inᵀ X_model, as rows


def scene_to_model(verts: Tensor, frame: str, input_R: Optional[Tensor]) -> Tensor:
    return verts if frame != "input_view" else verts @ input_R.reshape(3, 3).to(verts).T


def extract_mesh(net: Any, triplanes: Tensor, input_R: Tensor, cfg: MeshConfig) -> Mesh:
    """The reconstruction's mesh with vertex colours, in the scene frame (see the module doc)."""
    from ..geometry.extract import extract_isosurface

    field = net.conditioned_field(triplanes)
    if hasattr(net.renderer, "extract_mesh"):
        v, f = net.renderer.extract_mesh(field, triplanes[:1], resolution=cfg.dmtet_resolution)[0]
        verts_m, faces = v.detach().float(), f.detach().long().cpu().numpy()
        method, stats = "dmtet", {"resolution": cfg.dmtet_resolution}
    else:
        radius = float(getattr(net.renderer, "radius", 0.87))
        bound = float(cfg.bound) if cfg.bound else radius
        verts_np, faces, stats = extract_isosurface(density_query(net, field, triplanes, radius), cfg.resolution,
                                                    level=cfg.level, bound=bound, coarse=cfg.coarse,
                                                    chunk=cfg.chunk, device=triplanes.device)
        verts_m = torch.from_numpy(verts_np).to(triplanes.device)
        method = "marching_cubes"
        stats = {**stats, "level": cfg.level, "bound": bound}
    feats = vertex_features(field, triplanes, verts_m, cfg.chunk).cpu().numpy()
    verts = model_to_scene(verts_m, net.frame, input_R).cpu().numpy().astype(np.float32)
    emb = feats[:, 3:] if feats.shape[1] > 3 else None
    return Mesh(verts, np.ascontiguousarray(faces, dtype=np.int64), feats[:, :3], emb, method, stats)


def _rgba(rgb: np.ndarray) -> np.ndarray:
    c = (np.clip(rgb, 0, 1) * 255 + 0.5).astype(np.uint8)
    return np.concatenate([c, np.full((len(c), 1), 255, np.uint8)], 1)


def _trimesh(mesh: Mesh, attributes: Optional[Dict[str, np.ndarray]] = None):
    import trimesh

    return trimesh.Trimesh(mesh.verts, mesh.faces, vertex_colors=_rgba(mesh.rgb), process=False, validate=False,
                           vertex_attributes=attributes or {})


def _write(path: Path, data) -> Path:
    mode = "w" if isinstance(data, str) else "wb"
    with atomic_path(path) as tmp, open(tmp, mode) as f:
        f.write(data)
    return path


def export_mesh(mesh: Mesh, folder: Path) -> Dict[str, Path]:
    """Write ``mesh.obj``, ``mesh.ply`` and ``mesh.glb`` into ``folder``; returns name -> path."""
    import trimesh

    folder = Path(folder)
    emb = mesh.embedding
    ply_attr = {} if emb is None else {f"embedding_{k}": emb[:, k].astype(np.float32) for k in range(emb.shape[1])}
    glb_attr = {} if emb is None else {"_EMBEDDING": emb.astype(np.float32)}
    scene = trimesh.Scene()
    scene.add_geometry(_trimesh(mesh, glb_attr), geom_name="mouse", node_name="mouse", transform=Z_UP_TO_Y_UP)
    return {"obj": _write(folder / "mesh.obj", _trimesh(mesh).export(file_type="obj", include_normals=False)),
            "ply": _write(folder / "mesh.ply", _trimesh(mesh, ply_attr).export(file_type="ply")),
            "glb": _write(folder / "mesh.glb", scene.export(file_type="glb"))}


def mesh_tensors(mesh: Mesh, device: Any = "cpu") -> Tuple[Tensor, Tensor, Tensor, Optional[Tensor]]:
    """(verts (M,3), faces (F,3) long, rgb (M,3), embedding (M,E) or None) as tensors on ``device``."""
    t = lambda a: torch.as_tensor(a, device=device)  # noqa: E731
    return t(mesh.verts), t(mesh.faces).long(), t(mesh.rgb), None if mesh.embedding is None else t(mesh.embedding)


__all__ = ["MeshConfig", "Mesh", "extract_mesh", "export_mesh", "density_query", "vertex_features",
           "model_to_scene", "scene_to_model", "mesh_tensors", "Z_UP_TO_Y_UP"]
