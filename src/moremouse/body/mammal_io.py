"""Reading a MAMMAL mouse model folder (format: shared/assets/mammal_mouse/FORMAT.md).

Every reader checks shapes and names the offending file in its error message (one
:class:`~moremouse.errors.InputError` line). The folder's pickles are downloaded files, so they go
through the restricted unpickler of :mod:`moremouse.utils.safe_pickle` (numpy arrays, scipy sparse
matrices and plain containers only): a pickle that names any other code is refused, never run.
"""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import numpy as np

from ..errors import InputError, InputNotFoundError
from ..utils.files import parse_json, read_text
from ..utils.safe_pickle import load_pickle

TXT = "mouse_txt"


def _need(path: Path, what: str) -> Path:
    if not path.is_file():
        raise InputNotFoundError(f"MAMMAL model file missing: {path} (expected {what})")
    return path


def load_txt(path: Path, shape, dtype=np.float64, what: str = "") -> np.ndarray:
    """np.loadtxt with a shape check; shape entries of None are free."""
    _need(path, what or f"a text array of shape {shape}")
    try:
        a = np.loadtxt(path, dtype=dtype, ndmin=len(shape))
    except UnicodeDecodeError as exc:
        raise InputError(f"{path}: not a text file (byte {exc.start} is not UTF-8; expected a {shape} "
                         f"{np.dtype(dtype).name} text array)") from exc
    except ValueError as exc:
        raise InputError(f"{path}: could not parse as a {shape} {np.dtype(dtype).name} text array ({exc})") from exc
    if a.ndim != len(shape) or any(s is not None and s != n for s, n in zip(shape, a.shape)):
        raise InputError(f"{path}: expected an array of shape {shape}, got {a.shape}")
    return a


def load_pickle_array(path: Path, shape, what: str = "") -> np.ndarray:
    _need(path, what or f"a pickled list/array of shape {shape}")
    obj = load_pickle(path, f"pickle of a {shape} array")
    try:
        a = np.asarray(obj, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{path}: expected a pickled {shape} array, got {type(obj).__name__} ({exc})") from exc
    if a.shape != tuple(shape):
        raise InputError(f"{path}: expected shape {tuple(shape)}, got {a.shape}")
    return a


def load_mammal_dir(model_dir, with_pkl: bool = False) -> dict:
    """All arrays of a MAMMAL model folder in the files' units (decimetres)."""
    root = Path(model_dir)
    if not root.is_dir():
        raise FileNotFoundError(f"MAMMAL model folder not found: {root} (expected a folder with mouse_txt/)")
    t = root / TXT
    d = {}
    d["vertices"] = load_txt(t / "vertices.txt", (None, 3))
    V = len(d["vertices"])
    d["faces"] = load_txt(t / "faces_vert.txt", (None, 3), np.int64)
    F = len(d["faces"])
    d["uv_faces"] = load_txt(t / "faces_tex.txt", (F, 3), np.int64)
    d["uvs"] = load_txt(t / "textures.txt", (None, 2))
    d["t_pose_joints"] = load_txt(t / "t_pose_joints.txt", (None, 3))
    J = len(d["t_pose_joints"])
    d["parents"] = load_txt(t / "parents.txt", (J,), np.int64)
    names_path = _need(t / "joint_names.txt", f"{J} joint names, one per line")
    d["joint_names"] = read_text(names_path, "joint names, one per line").split()
    if len(d["joint_names"]) != J:
        raise InputError(f"{names_path}: expected {J} joint names, got {len(d['joint_names'])}")
    sw = load_txt(t / "skinning_weights.txt", (None, 3), what="rows 'joint_id vertex_id weight'")
    ji, vi = sw[:, 0].astype(np.int64), sw[:, 1].astype(np.int64)
    if ji.min() < 0 or ji.max() >= J or vi.min() < 0 or vi.max() >= V:
        raise InputError(f"{t / 'skinning_weights.txt'}: joint/vertex ids out of range (J={J}, V={V})")
    W = np.zeros((V, J))
    np.add.at(W, (vi, ji), sw[:, 2])
    d["weights"] = W
    d["rest_rot"] = load_pickle_array(t / "init_joint_rot_mat.pkl", (J, 3, 3))
    d["rest_offsets"] = load_pickle_array(t / "init_joint_trans.pkl", (J, 3))
    d["rest_rotvec"] = load_pickle_array(t / "init_joint_rotvec.pkl", (J, 3))
    d["bone_mapper"] = load_txt(t / "bone_length_mapper.txt", (J,), np.int64)
    for key, n, path in (("faces", V, "faces_vert.txt"), ("uv_faces", len(d["uvs"]), "faces_tex.txt")):
        if d[key].min() < 0 or d[key].max() >= n:
            raise InputError(f"{t / path}: indices out of range [0, {n})")
    d["keypoints"] = load_keypoint_mapper(root / "keypoint22_mapper.json", V, J)
    if with_pkl:
        d["pkl"] = load_mouse_pkl(root / "mouse.pkl")
    return d


def load_keypoint_mapper(path: Path, V: int, J: int, K: int = 22):
    """keypoint22_mapper.json -> (kp_vert (K,V), kp_joint (K,J)) mean-regressor matrices."""
    _need(path, '{"mapper": [{"keypoint", "type": "V"|"J", "ids"}, ...]}')
    try:
        entries = parse_json(read_text(path, "keypoint mapper JSON"), path, "keypoint mapper JSON")["mapper"]
        kv, kj = np.zeros((K, V)), np.zeros((K, J))
        for e in entries:
            k = int(e["keypoint"])
            if k >= K:
                continue
            ids = [int(i) for i in e["ids"]]
            target = {"V": kv, "J": kj}[e["type"]]
            target[k] = 0.0
            target[k, ids] = 1.0 / len(ids)
    except (ValueError, KeyError, TypeError, IndexError) as exc:
        if isinstance(exc, InputError):
            raise
        raise InputError(f"{path}: malformed keypoint mapper ({type(exc).__name__}: {exc})") from exc
    missing = np.nonzero((kv.sum(1) + kj.sum(1)) == 0)[0]
    if len(missing):
        raise InputError(f"{path}: no entry for keypoints {missing.tolist()}")
    return kv, kj


def load_mouse_pkl(path: Path) -> Optional[dict]:
    """The optional one-file model ``mouse.pkl`` (needs scipy for its sparse weights)."""
    _need(path, "the pickled MAMMAL model dict")
    obj = load_pickle(path, "MAMMAL pickle")
    if not isinstance(obj, dict):
        raise InputError(f"{path}: expected the pickled MAMMAL model dict, got {type(obj).__name__}")
    return obj
