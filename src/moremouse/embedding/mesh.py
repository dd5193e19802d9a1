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
    """Read a triangle mesh: an OBJ, a file trimesh can load (ply, off, stl, ...) or a MAMMAL
    ``mouse_txt`` folder (``vertices.txt`` + ``faces_vert.txt``). Returns (V,3), (F,3).

    Every vertex of the file is kept in the file's order, also vertices no face uses, so the
    embedding's rows line up with the file's vertices: OBJs go through the project's own reader
    (polygons fan-triangulated), and trimesh (``process=False``) must return as many vertices as
    the file declares, else the file is refused with both counts. A bad file is one
    :class:`~moremouse.errors.InputError` line naming it.
    """
    from ..body.mammal_io import load_txt
    from ..errors import InputError, InputNotFoundError
    from ..utils.obj import read_obj_mesh

    p = Path(path).expanduser()
    if p.is_dir():
        vf, ff = p / "vertices.txt", p / "faces_vert.txt"
        if not (vf.is_file() and ff.is_file()):
            raise InputNotFoundError(f"{p}: a mesh folder must hold vertices.txt and faces_vert.txt (MAMMAL mouse_txt)")
        v, f = load_txt(vf, (None, 3)), load_txt(ff, (None, 3), np.int64)
    elif p.suffix.lower() == ".obj":
        m = read_obj_mesh(p, np.float64, what="mesh file", triangulate=True)
        v, f = m["vertices"], m["faces"]
    else:
        v, f = _trimesh_arrays(p)
    try:
        return as_mesh_arrays(v, f)
    except ValueError as exc:
        raise InputError(f"{p}: {exc}") from exc


def _trimesh_arrays(p: Path) -> Tuple[np.ndarray, np.ndarray]:
    """(V,3), (F,3) of a mesh file trimesh reads, with every declared vertex kept."""
    from ..errors import InputError, InputNotFoundError

    if not p.is_file():
        raise InputNotFoundError(f"mesh file {p} not found")
    import trimesh

    try:  # process=False keeps the vertex order (so colours map back to the file's vertices)
        m = trimesh.load(p, force="mesh", process=False, maintain_order=True)
    except Exception as exc:  # trimesh's loaders raise bare ValueError / KeyError / ... ("Not a ply file!")
        detail = " ".join(str(exc).split())[:120] or type(exc).__name__
        raise InputError(f"{p}: not a readable mesh file ({type(exc).__name__}: {detail})") from exc
    if not hasattr(m, "faces") or len(m.faces) == 0:
        raise InputError(f"{p}: expected a triangle mesh, found no faces")
    declared = _declared_vertices(p)
    if declared is not None and declared != len(m.vertices):
        raise InputError(f"{p}: the file declares {declared} vertices but the reader kept {len(m.vertices)}; "
                         "embedding rows would not line up with the file's vertices (convert it to OBJ)")
    return np.asarray(m.vertices), np.asarray(m.faces)


def _declared_vertices(p: Path):
    """The vertex count a PLY / OFF header declares, or None."""
    try:
        with open(p, "rb") as fh:
            head = fh.read(4096).decode("latin1").splitlines()
    except OSError:
        return None
    if head and head[0].strip() == "ply":
        for line in head:
            parts = line.split()
            if parts[:2] == ["element", "vertex"] and len(parts) == 3 and parts[2].isdigit():
                return int(parts[2])
    if head and head[0].strip().upper().endswith("OFF"):
        rows = [ln.split() for ln in head[1:] if ln.strip() and not ln.startswith("#")]
        if rows and rows[0][0].isdigit():
            return int(rows[0][0])
    return None
