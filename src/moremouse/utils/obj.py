"""Triangle OBJ reader that keeps the file's vertex order and its separate UV indexing."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Dict, List

import numpy as np

from ..errors import InputError
from .files import existing_file, read_text


def _corner_index(token: str, count: int) -> int:
    """0-based index of an OBJ corner reference (1-based, or negative = relative to the end)."""
    i = int(token)
    if i == 0:
        raise ValueError("OBJ indices start at 1")
    return i - 1 if i > 0 else count + i


def _fan(corners: List[int]) -> List[List[int]]:
    return [[corners[0], corners[k], corners[k + 1]] for k in range(1, len(corners) - 1)]


def read_obj_mesh(path: os.PathLike, dtype=np.float32, what: str = "mesh file",
                  triangulate: bool = False) -> Dict[str, np.ndarray]:
    """Vertices (V,3), faces (F,3) and, when present, uvs (T,2) / uv_faces (F,3) of a triangle OBJ.

    The file's own vertex order is kept, every ``v`` line included (vertices no face uses are
    kept too, so per-vertex data such as embeddings line up with the file): no welding, and no
    splitting of vertices at UV seams (trimesh's loader makes one vertex per (v, vt) pair and drops
    unreferenced vertices). Polygons with more than three corners are an error unless
    ``triangulate`` (fan triangulation). ``what`` names the file in error messages.
    """
    path = existing_file(path, what)
    v, vt, f, ft = [], [], [], []
    for ln, line in enumerate(read_text(path, f"{what} (a text OBJ)").splitlines(), 1):
        corners = [c.split("/") for c in line.split()[1:]] if line.startswith("f ") else None
        if corners is not None and (len(corners) < 3 or (len(corners) != 3 and not triangulate)):
            raise InputError(f"{path}:{ln}: only triangle faces are supported, got {len(corners)} corners")
        try:
            if line.startswith("v "):
                v.append([float(x) for x in line.split()[1:4]])
            elif line.startswith("vt "):
                vt.append([float(x) for x in line.split()[1:3]])
            elif corners is not None:
                f.extend(_fan([_corner_index(c[0], len(v)) for c in corners]))
                if all(len(c) > 1 and c[1] for c in corners):
                    ft.extend(_fan([_corner_index(c[1], len(vt)) for c in corners]))
        except ValueError as exc:
            raise InputError(f"{path}:{ln}: malformed line {line.rstrip()!r}") from exc
    if not v or not f:
        raise InputError(f"{path}: expected 'v' and 'f' lines of a triangle OBJ")
    if any(len(x) != 3 for x in v):
        raise InputError(f"{path}: every 'v' line needs 3 coordinates")
    out = {"vertices": np.asarray(v, dtype), "faces": np.asarray(f, np.int64)}
    if out["faces"].min() < 0 or out["faces"].max() >= len(v):
        raise InputError(f"{path}: expected triangle faces indexing {len(v)} vertices "
                         "(1-based; negative = from the end)")
    if vt and len(ft) == len(f):
        out["uvs"] = np.asarray(vt, np.float32)
        out["uv_faces"] = np.asarray(ft, np.int64)
    return out


__all__ = ["read_obj_mesh"]
