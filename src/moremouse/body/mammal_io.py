"""Reading a MAMMAL mouse model folder (format: shared/assets/mammal_mouse/FORMAT.md).

Every reader checks shapes and names the offending file in its error message.
"""

from __future__ import annotations

import json
import pickle
from pathlib import Path
from typing import Optional

import numpy as np

TXT = "mouse_txt"


def _need(path: Path, what: str) -> Path:
    if not path.is_file():
        raise FileNotFoundError(f"MAMMAL model file missing: {path} (expected {what})")
    return path


def load_txt(path: Path, shape, dtype=np.float64, what: str = "") -> np.ndarray:
    """np.loadtxt with a shape check; shape entries of None are free."""
    _need(path, what or f"a text array of shape {shape}")
    try:
        a = np.loadtxt(path, dtype=dtype, ndmin=len(shape))
    except ValueError as exc:
        raise ValueError(f"{path}: could not parse as a {shape} {np.dtype(dtype).name} text array ({exc})") from exc
    if a.ndim != len(shape) or any(s is not None and s != n for s, n in zip(shape, a.shape)):
        raise ValueError(f"{path}: expected an array of shape {shape}, got {a.shape}")
    return a


def load_pickle_array(path: Path, shape, what: str = "") -> np.ndarray:
    _need(path, what or f"a pickled list/array of shape {shape}")
    try:
        with open(path, "rb") as fh:
            a = np.asarray(pickle.load(fh), dtype=np.float64)  # trusted model asset, not user data
    except Exception as exc:  # truncated / not a pickle
        raise ValueError(f"{path}: not a readable pickle of a {shape} array ({type(exc).__name__}: {exc})") from exc
    if a.shape != tuple(shape):
        raise ValueError(f"{path}: expected shape {tuple(shape)}, got {a.shape}")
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
    d["joint_names"] = names_path.read_text().split()
    if len(d["joint_names"]) != J:
        raise ValueError(f"{names_path}: expected {J} joint names, got {len(d['joint_names'])}")
    sw = load_txt(t / "skinning_weights.txt", (None, 3), what="rows 'joint_id vertex_id weight'")
    ji, vi = sw[:, 0].astype(np.int64), sw[:, 1].astype(np.int64)
    if ji.min() < 0 or ji.max() >= J or vi.min() < 0 or vi.max() >= V:
        raise ValueError(f"{t / 'skinning_weights.txt'}: joint/vertex ids out of range (J={J}, V={V})")
    W = np.zeros((V, J))
    np.add.at(W, (vi, ji), sw[:, 2])
    d["weights"] = W
    d["rest_rot"] = load_pickle_array(t / "init_joint_rot_mat.pkl", (J, 3, 3))
    d["rest_offsets"] = load_pickle_array(t / "init_joint_trans.pkl", (J, 3))
    d["rest_rotvec"] = load_pickle_array(t / "init_joint_rotvec.pkl", (J, 3))
    d["bone_mapper"] = load_txt(t / "bone_length_mapper.txt", (J,), np.int64)
    for key, n, path in (("faces", V, "faces_vert.txt"), ("uv_faces", len(d["uvs"]), "faces_tex.txt")):
        if d[key].min() < 0 or d[key].max() >= n:
            raise ValueError(f"{t / path}: indices out of range [0, {n})")
    d["keypoints"] = load_keypoint_mapper(root / "keypoint22_mapper.json", V, J)
    if with_pkl:
        d["pkl"] = load_mouse_pkl(root / "mouse.pkl")
    return d


def load_keypoint_mapper(path: Path, V: int, J: int, K: int = 22):
    """keypoint22_mapper.json -> (kp_vert (K,V), kp_joint (K,J)) mean-regressor matrices."""
    _need(path, '{"mapper": [{"keypoint", "type": "V"|"J", "ids"}, ...]}')
    try:
        entries = json.loads(path.read_text())["mapper"]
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
        raise ValueError(f"{path}: malformed keypoint mapper ({type(exc).__name__}: {exc})") from exc
    missing = np.nonzero((kv.sum(1) + kj.sum(1)) == 0)[0]
    if len(missing):
        raise ValueError(f"{path}: no entry for keypoints {missing.tolist()}")
    return kv, kj


def load_mouse_pkl(path: Path) -> Optional[dict]:
    """The optional one-file model ``mouse.pkl`` (needs scipy for its sparse weights)."""
    _need(path, "the pickled MAMMAL model dict")
    try:
        with open(path, "rb") as fh:
            return pickle.load(fh)
    except Exception as exc:
        raise ValueError(f"{path}: not a readable MAMMAL pickle ({type(exc).__name__}: {exc})") from exc
