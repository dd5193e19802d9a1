"""Triangle OBJ reader that keeps the file's vertex order and its separate UV indexing."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Dict

import numpy as np


def read_obj_mesh(path: os.PathLike, dtype=np.float32, what: str = "mesh file") -> Dict[str, np.ndarray]:
    """Vertices (V,3), faces (F,3) and, when present, uvs (T,2) / uv_faces (F,3) of a triangle OBJ.

    The file's own vertex order is kept: no welding, and no splitting of vertices at UV seams
    (trimesh's loader makes one vertex per (v, vt) pair, so a textured MAMMAL fit would come back
    with more vertices than the model). ``what`` names the file in error messages.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{what} not found: {path} (expected a triangle OBJ with v/f lines)")
    v, vt, f, ft = [], [], [], []
    with open(path) as fh:
        for ln, line in enumerate(fh, 1):
            corners = [c.split("/") for c in line.split()[1:]] if line.startswith("f ") else None
            if corners is not None and len(corners) != 3:
                raise ValueError(f"{path}:{ln}: only triangle faces are supported, got {len(corners)} corners")
            try:
                if line.startswith("v "):
                    v.append([float(x) for x in line.split()[1:4]])
                elif line.startswith("vt "):
                    vt.append([float(x) for x in line.split()[1:3]])
                elif corners is not None:
                    f.append([int(c[0]) for c in corners])
                    if all(len(c) > 1 and c[1] for c in corners):
                        ft.append([int(c[1]) for c in corners])
            except ValueError as exc:
                raise ValueError(f"{path}:{ln}: malformed line {line.rstrip()!r}") from exc
    if not v or not f:
        raise ValueError(f"{path}: expected 'v' and 'f' lines of a triangle OBJ")
    out = {"vertices": np.asarray(v, dtype), "faces": np.asarray(f, np.int64) - 1}
    if out["vertices"].shape[1] != 3 or out["faces"].min() < 0 or out["faces"].max() >= len(v):
        raise ValueError(f"{path}: expected triangle faces indexing {len(v)} vertices (1-based, no negatives)")
    if vt and len(ft) == len(f):
        out["uvs"] = np.asarray(vt, np.float32)
        out["uv_faces"] = np.asarray(ft, np.int64) - 1
    return out


__all__ = ["read_obj_mesh"]
