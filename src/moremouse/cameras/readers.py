"""Readers for real calibrations: DANNCE / Label3D (``label3d_dannce.mat``, ``cameras.json``)
and anipose / aniposelib (``calibration.toml``). All return :class:`Cameras` in OpenCV convention,
checked where they are read (:func:`moremouse.cameras.camera.check_calibration`: finite values, focal
lengths > 0, a non-singular K, a rotation R), so a bad calibration is one error line before any work.

DANNCE stores MATLAB row-vector matrices: ``X_cam = X @ r + t``, ``[u v 1] = [xd yd 1] @ K``.
So R = rᵀ and K = Kᵀ (K keeps DANNCE's non-zero skew).
"""

from __future__ import annotations

from typing import Optional, Sequence

import numpy as np
import torch

from ..errors import InputError
from ..geometry.rotations import axis_angle_to_matrix
from ..utils.files import existing_file, read_json, read_toml
from .camera import Cameras, check_calibration

#: Raw markerless_mouse_1 video size.
DANNCE_SIZE = (1152, 1024)


def _need(path: str) -> None:
    existing_file(path, "calibration file")


def _dannce_cameras(entries: Sequence[dict], width: int, height: int, dtype) -> Cameras:
    K = np.stack([np.asarray(e["K"], float).reshape(3, 3).T for e in entries])
    R = np.stack([np.asarray(e["r"], float).reshape(3, 3).T for e in entries])
    t = np.stack([np.asarray(e["t"], float).reshape(3) for e in entries])
    rd = [np.asarray(e["RDistort"], float).reshape(-1) for e in entries]
    td = [np.asarray(e["TDistort"], float).reshape(-1) for e in entries]
    dist = np.stack([[r[0], r[1], p[0], p[1], r[2] if r.size > 2 else 0.0] for r, p in zip(rd, td)])
    names = [str(e["name"]) for e in entries]
    return Cameras(torch.tensor(K, dtype=dtype), torch.tensor(R, dtype=dtype), torch.tensor(t, dtype=dtype),
                   width, height, torch.tensor(dist, dtype=dtype), names, near=1.0, far=1.0e4)


def read_dannce_mat(path: str, size=DANNCE_SIZE, dtype=torch.float32) -> Cameras:
    """Read ``label3d_dannce.mat`` (Label3D ``params`` struct array + ``camnames``)."""
    _need(path)
    import scipy.io

    try:
        m = scipy.io.loadmat(path)
    except Exception as exc:  # scipy's MatReadError / ValueError / OSError name no file
        raise InputError(f"{path}: not a readable MATLAB .mat file ({type(exc).__name__}: {exc})") from exc
    try:
        params, camnames = m["params"], m["camnames"]
        names = [str(np.asarray(c).reshape(-1)[0]) for c in camnames.reshape(-1)]
        entries = []
        for i, p in enumerate(params.reshape(-1)):
            s = p.reshape(-1)[0] if isinstance(p, np.ndarray) and p.dtype.names is None else p
            s = s.reshape(-1)[0] if isinstance(s, np.ndarray) else s
            entries.append({"name": names[i], "K": s["K"], "r": s["r"], "t": s["t"],
                            "RDistort": s["RDistort"], "TDistort": s["TDistort"]})
    except (KeyError, IndexError, ValueError) as exc:
        raise InputError(f"{path}: not a Label3D/DANNCE calibration (need 'params' with K, r, t, "
                         f"RDistort, TDistort and 'camnames'): {exc}") from exc
    return check_calibration(_dannce_cameras(entries, size[0], size[1], dtype), path)


def read_dannce_json(path: str, size=DANNCE_SIZE, dtype=torch.float32) -> Cameras:
    """Read the plain-JSON form of the DANNCE calibration (keys K_matlab, r_matlab, t, RDistort, TDistort)."""
    _need(path)
    d = read_json(path, "DANNCE calibration JSON")
    try:
        entries = [{"name": c["name"], "K": c["K_matlab"], "r": c["r_matlab"], "t": c["t"],
                    "RDistort": c["RDistort"], "TDistort": c["TDistort"]} for c in d["cameras"]]
    except (KeyError, TypeError) as exc:
        raise InputError(f"{path}: expected 'cameras' with K_matlab, r_matlab, t, RDistort, TDistort: {exc}") from exc
    return check_calibration(_dannce_cameras(entries, size[0], size[1], dtype), path)


def read_anipose_toml(path: str, dtype=torch.float32) -> Cameras:
    """Read an anipose ``calibration.toml`` ([cam_i] name, size, matrix, distortions, rotation, translation)."""
    _need(path)
    d = read_toml(path, "anipose calibration.toml")
    cams = [v for k, v in sorted(d.items()) if k.startswith("cam_") and isinstance(v, dict)]
    if not cams:
        raise InputError(f"{path}: no [cam_N] tables found (anipose calibration format expected)")
    try:
        sizes = {tuple(int(s) for s in c["size"]) for c in cams}
        if len(sizes) != 1:
            raise ValueError(f"cameras have different image sizes {sorted(sizes)}")
        (w, h), = sizes
        K = np.stack([np.asarray(c["matrix"], float) for c in cams])
        rvecs = np.stack([np.asarray(c["rotation"], float).reshape(3) for c in cams])  # OpenCV Rodrigues vectors
        R = axis_angle_to_matrix(torch.as_tensor(rvecs, dtype=torch.float64)).numpy()
        t = np.stack([np.asarray(c["translation"], float) for c in cams])
        dist = np.zeros((len(cams), 5))
        for i, c in enumerate(cams):
            dd = np.asarray(c.get("distortions", []), float).reshape(-1)[:5]
            dist[i, : dd.size] = dd
        names = [str(c.get("name", f"cam{i}")) for i, c in enumerate(cams)]
    except (KeyError, ValueError) as exc:
        raise InputError(f"{path}: malformed anipose calibration: {exc}") from exc
    return check_calibration(Cameras(torch.tensor(K, dtype=dtype), torch.tensor(R, dtype=dtype),
                                     torch.tensor(t, dtype=dtype), w, h, torch.tensor(dist, dtype=dtype), names,
                                     near=1.0, far=1.0e5), path)


def read_cameras(path: str, size: Optional[Sequence[int]] = None, dtype=torch.float32) -> Cameras:
    """Read any supported calibration by file name / content."""
    if path.endswith(".mat"):
        return read_dannce_mat(path, tuple(size) if size else DANNCE_SIZE, dtype)
    if path.endswith(".toml"):
        return read_anipose_toml(path, dtype)
    if path.endswith(".json"):
        _need(path)
        d = read_json(path, "camera JSON")
        cams = d.get("cameras") if isinstance(d, dict) else None
        if cams and "K_matlab" in cams[0]:
            return read_dannce_json(path, tuple(size) if size else DANNCE_SIZE, dtype)
        return Cameras.load(path, dtype)
    raise InputError(f"unknown calibration format: {path} (expected .mat, .toml or .json)")
