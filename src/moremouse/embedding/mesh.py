"""Mesh input handling for the geodesic embedding: validation, connected components, bridges.

MAMMAL's mesh has 18 connected components (body skin, two eyeballs, 15 mouth parts). Geodesic
distance between components is undefined, so every smaller component is joined to the largest
one (the "hub", the body skin) through one Euclidean bridge: the closest vertex pair between the
component and the hub. Distances then stay finite and respect the surface inside each part.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, List, Tuple

import numpy as np

if TYPE_CHECKING:
    import scipy.sparse as sp


def as_mesh_arrays(vertices, faces) -> Tuple[np.ndarray, np.ndarray]:
    """Validate and convert a mesh to numpy: vertices (V,3) float64, faces (F,3) int64."""
    if hasattr(vertices, "detach"):
        vertices = vertices.detach().cpu().numpy()
    if hasattr(faces, "detach"):
        faces = faces.detach().cpu().numpy()
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces)
    if v.ndim != 2 or v.shape[1] != 3 or len(v) < 2:
        raise ValueError(f"vertices must have shape (V,3) with V >= 2, got {v.shape}")
    if f.ndim != 2 or f.shape[1] != 3 or len(f) == 0:
        raise ValueError(f"faces must have shape (F,3) with F >= 1 (triangles), got {f.shape}")
    if not np.issubdtype(f.dtype, np.integer):
        if not np.all(np.mod(f, 1) == 0):
            raise ValueError("faces must hold integer vertex indices")
    f = f.astype(np.int64)
    if f.min() < 0 or f.max() >= len(v):
        raise ValueError(f"face indices must lie in [0, {len(v) - 1}], got [{f.min()}, {f.max()}]")
    if not np.all(np.isfinite(v)):
        raise ValueError("vertices contain NaN or inf")
    return v, f


def vertex_adjacency(num_vertices: int, faces: np.ndarray) -> sp.csr_matrix:
    """Symmetric (V,V) sparse matrix of mesh edges (value 1)."""
    import scipy.sparse as sp  # scipy imports lazily: registry load stays fast

    i = faces[:, [0, 1, 2]].ravel()
    j = faces[:, [1, 2, 0]].ravel()
    a = sp.coo_matrix((np.ones(len(i)), (i, j)), shape=(num_vertices, num_vertices)).tocsr()
    return ((a + a.T) > 0).astype(np.float64)


@dataclass
class Component:
    """One connected piece of the mesh.

    Attributes:
        vertices: (n,) indices into the full mesh.
        faces: (f,3) faces re-indexed into ``vertices`` (empty for an isolated vertex).
        bridge_local: index (into ``vertices``) of the bridge end on this component; -1 for the hub.
        bridge_hub: full-mesh index of the hub vertex the bridge lands on; -1 for the hub.
        bridge_length: Euclidean length of the bridge (0 for the hub).
    """

    vertices: np.ndarray
    faces: np.ndarray
    bridge_local: int = -1
    bridge_hub: int = -1
    bridge_length: float = 0.0


def split_components(vertices: np.ndarray, faces: np.ndarray) -> List[Component]:
    """Connected components, largest (the hub) first, each non-hub one with its Euclidean bridge.

    Vertices referenced by no face become single-vertex components (bridged like the others).
    """
    from scipy.sparse import csgraph
    from scipy.spatial import cKDTree

    n = len(vertices)
    ncomp, labels = csgraph.connected_components(vertex_adjacency(n, faces), directed=False)
    sizes = np.bincount(labels, minlength=ncomp)
    order = np.argsort(-sizes, kind="stable")
    face_label = labels[faces[:, 0]]
    remap = np.empty(n, dtype=np.int64)
    comps: List[Component] = []
    for c in order:
        idx = np.flatnonzero(labels == c)
        remap[idx] = np.arange(len(idx))
        comps.append(Component(vertices=idx, faces=remap[faces[face_label == c]]))
    hub = comps[0].vertices
    if len(comps) > 1:
        tree = cKDTree(vertices[hub])
        for comp in comps[1:]:
            dist, nn = tree.query(vertices[comp.vertices])
            k = int(np.argmin(dist))
            comp.bridge_local, comp.bridge_hub, comp.bridge_length = k, int(hub[nn[k]]), float(dist[k])
    return comps


def load_mesh_file(path) -> Tuple[np.ndarray, np.ndarray]:
    """Read a triangle mesh: a file trimesh can load (obj, ply, off, stl, ...) or a MAMMAL
    ``mouse_txt`` folder (``vertices.txt`` + ``faces_vert.txt``). Returns (V,3), (F,3)."""
    p = Path(path).expanduser()
    if p.is_dir():
        vf, ff = p / "vertices.txt", p / "faces_vert.txt"
        if not (vf.is_file() and ff.is_file()):
            raise FileNotFoundError(f"{p}: a mesh folder must hold vertices.txt and faces_vert.txt (MAMMAL mouse_txt)")
        return as_mesh_arrays(np.loadtxt(vf), np.loadtxt(ff, dtype=np.int64))
    if not p.is_file():
        raise FileNotFoundError(f"mesh file {p} not found")
    import trimesh

    # process=False keeps the vertex order (so colours map back to the file's vertices).
    m = trimesh.load(p, force="mesh", process=False)
    if not hasattr(m, "faces") or len(m.faces) == 0:
        raise ValueError(f"{p}: expected a triangle mesh, found no faces")
    return as_mesh_arrays(m.vertices, m.faces)
