"""Real poses: Ψ fitted to the 81 hand-labelled 3D frames of DANNCE's markerless_mouse_1 (issue #20 §3).

The labels (``real/markerless_mouse_1/labels.npz`` of the real assets: ``keypoints3d_mm`` (81,22,3)
in the DANNCE world frame, mm, floor z = 0, NaN = not labelled; ``frame_index`` (81,) video frames
0..17999) are fitted with :func:`~moremouse.body.fit_keypoints.fit_body_to_keypoints` through the
body's own 22-keypoint regressor (MAMMAL: ``keypoint22_mapper.json``; procedural: joint means).
Ψ and the residuals are cached in the user cache (``cache_dir("fits")``, never beside the assets),
keyed by the body's geometry config, the fit options and the labels file's SHA-1; the labels are
real data, so neither they nor the fitted Ψ are ever part of the repository.

:data:`SPLIT_FRAMES` splits by video frame index as the paper splits markerless_mouse_1 (train on the
first 6000 of its 18000 frames, test on the last 6000): train 0–5999 (40 labelled frames), val
6000–11999 (26, used by neither), test 12000–17999 (15).

    python scripts/fit_dannce_poses.py [--body procedural|mammal] [--refit]
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path
from typing import Any, Callable, Dict, Optional, Tuple

import numpy as np

from ..errors import InputError, InputNotFoundError
from .base import PoseParams
from .keypoints import MOUSE22_NAMES

LABELS = "real/markerless_mouse_1/labels.npz"
NUM_VIDEO_FRAMES = 18000
#: [start, stop) video frames of each split (the paper: first 6000 train, last 6000 test)
SPLIT_FRAMES = {"train": (0, 6000), "val": (6000, 12000), "test": (12000, 18000)}
#: snout (keypoint ``nose``) height above the floor that counts as rearing (mm)
REARING_MM = 60.0
#: version of the fit (code and defaults); configs/pose_prior/dannce.yaml names it, so that a changed fit
#: also changes the dense-view dataset's folder hash. Bump both when the fit changes.
FIT_VERSION = 2

#: DANNCE mouse22 names (labels.npz ``keypoint_names``) in MOUSE22_NAMES order
DANNCE22_NAMES = ("EarL", "EarR", "Snout", "SpineF", "SpineM", "Tail(base)", "Tail(mid)", "Tail(end)",
                  "ForepawL", "WristL", "ElbowL", "ShoulderL", "ForepawR", "WristR", "ElbowR", "ShoulderR",
                  "HindpawL", "AnkleL", "KneeL", "HindpawR", "AnkleR", "KneeR")


def labels_path(assets_root: Optional[os.PathLike] = None) -> Path:
    """The labels file; one line naming it when the real assets (or it) are missing."""
    from ..utils.paths import assets_dir

    root = Path(assets_root) if assets_root is not None else assets_dir()
    if root is None:
        raise InputNotFoundError(f"DANNCE poses need the real asset {LABELS} but the real assets were not found "
                                 f"(set $MOREMOUSE_ASSETS or provide ../shared/assets)")
    p = root / LABELS
    if not p.is_file():
        raise InputNotFoundError(f"DANNCE poses need the real asset {LABELS}, not found under {root}")
    return p


def load_labels(assets_root: Optional[os.PathLike] = None) -> Dict[str, Any]:
    """{keypoints (N,22,3) float64 mm with NaN, frame_index (N,) int64, names (22,), path, sha1}."""
    path = labels_path(assets_root)
    try:
        with np.load(path, allow_pickle=False) as z:
            kp, fi = np.asarray(z["keypoints3d_mm"], np.float64), np.asarray(z["frame_index"], np.int64)
            names = [str(n) for n in z["keypoint_names"]] if "keypoint_names" in z.files else list(DANNCE22_NAMES)
    except (OSError, ValueError, KeyError) as exc:
        raise InputError(f"{path}: not a DANNCE labels file with keypoints3d_mm and frame_index ({exc})") from exc
    if kp.ndim != 3 or kp.shape[1:] != (22, 3) or fi.shape != (len(kp),):
        raise InputError(f"{path}: expected keypoints3d_mm (N,22,3) and frame_index (N,), got {kp.shape}, {fi.shape}")
    if tuple(names) != DANNCE22_NAMES:
        raise InputError(f"{path}: keypoint_names are not DANNCE's mouse22 order {DANNCE22_NAMES}, got {names}")
    if len(fi) and (fi.min() < 0 or fi.max() >= NUM_VIDEO_FRAMES or len(np.unique(fi)) != len(fi)):
        raise InputError(f"{path}: frame_index must be distinct video frames in [0, {NUM_VIDEO_FRAMES})")
    order = np.argsort(fi, kind="stable")
    sha1 = hashlib.sha1(path.read_bytes()).hexdigest()
    return {"keypoints": kp[order], "frame_index": fi[order], "names": list(MOUSE22_NAMES), "path": str(path),
            "sha1": sha1}


def split_mask(frame_index: np.ndarray, split: str) -> np.ndarray:
    """(N,) bool: labelled frames whose video frame lies in ``split`` (:data:`SPLIT_FRAMES`)."""
    if split not in SPLIT_FRAMES:
        raise ValueError(f"split must be one of {tuple(SPLIT_FRAMES)}, got {split!r}")
    a, b = SPLIT_FRAMES[split]
    fi = np.asarray(frame_index)
    return (fi >= a) & (fi < b)


def rearing(keypoints: np.ndarray, threshold_mm: float = REARING_MM) -> np.ndarray:
    """(N,) bool: frames whose snout (``nose``, keypoint 2) is more than ``threshold_mm`` above the floor."""
    z = np.asarray(keypoints)[:, MOUSE22_NAMES.index("nose"), 2]
    return np.nan_to_num(z, nan=-np.inf) > threshold_mm


def body_key(body) -> str:
    """A stable hash of everything of a body model that the keypoint fit depends on (mesh, skeleton,
    skinning, bone groups, keypoint regressor): the cache key part of the body, whatever config built it."""
    h = hashlib.sha1(type(body).__name__.encode())
    for name in ("rest_vertices", "faces", "parents", "rest_rot", "rest_offsets", "bone_group", "skin_weights",
                 "kp_vert", "kp_joint"):
        t = getattr(body, name)
        a = t.detach().cpu().numpy()
        h.update(name.encode() + str(a.shape).encode())
        h.update((a.astype(np.float64).round(6) if a.dtype.kind == "f" else a.astype(np.int64)).tobytes())
    return h.hexdigest()[:16]


def cache_paths(body, options: Optional[Dict[str, Any]], sha1: str,
                cache: Optional[os.PathLike] = None) -> Tuple[Path, Path]:
    """(npz, json) of the cached fit for this body model, fit options and labels file (user cache ``fits/``)."""
    from ..utils.output_folders import canonical
    from ..utils.paths import cache_dir

    from .fit_keypoints import KeypointFitOptions

    resolved = KeypointFitOptions.from_dict(options).as_dict()  # defaults spelled out: a new default refits
    key = canonical({"v": FIT_VERSION, "body": body_key(body), "options": resolved, "labels": sha1})
    stem = (Path(cache) if cache is not None else cache_dir("fits")) / (
        f"dannce_{type(body).__name__}-{hashlib.sha1(key.encode()).hexdigest()[:12]}")
    return stem.with_suffix(".npz"), stem.with_suffix(".json")


def dannce_poses(body, options: Optional[Dict[str, Any]] = None, *, assets_root: Optional[os.PathLike] = None,
                 cache: Optional[os.PathLike] = None, refit: bool = False,
                 progress: Optional[Callable[[str], None]] = None) -> Tuple[PoseParams, np.ndarray, Dict[str, Any]]:
    """(PoseParams (N,) float32, frame_index (N,) int64, report) of the labelled frames, in frame order.

    Reads the cache when it holds this fit, else fits (one thread: about 30 s for the procedural
    body, 1-1.5 min for MAMMAL) and writes it atomically. ``body``: the body model (an ArticulatedBody with
    a 22-keypoint regressor); ``options``: :class:`~moremouse.body.fit_keypoints.KeypointFitOptions`
    fields. The report holds the residual table (mm, visible keypoints: per keypoint median / p90
    over frames, overall), the rearing counts of the labels and of the fitted body, the split sizes."""
    import torch

    from ..utils.paths import atomic_path
    from .fit_keypoints import fit_body_to_keypoints

    labels = load_labels(assets_root)
    npz, rep_path = cache_paths(body, options, labels["sha1"], cache)
    if not refit and npz.is_file() and rep_path.is_file():
        try:
            with np.load(npz, allow_pickle=False) as d:
                params, fi = PoseParams.from_numpy_dict(d), np.asarray(d["frame_index"], np.int64)
            report = json.loads(rep_path.read_text())
            if np.array_equal(fi, labels["frame_index"]) and params.theta.shape[1] == body.num_joints:
                return params, fi, report
        except (OSError, ValueError, KeyError):  # a damaged cache is refitted
            pass
    say = progress or (lambda line: None)
    say(f"fitting {type(body).__name__} Ψ to the {len(labels['frame_index'])} DANNCE label frames of "
        f"{labels['path']} (once; cached in {npz.parent})")
    params, report = fit_body_to_keypoints(body, labels["keypoints"], options=options, progress=say)
    with torch.no_grad():
        kp_fit = body(params.to(device=body.rest_vertices.device)).keypoints.double().cpu().numpy()
    fi = labels["frame_index"]
    report.update({
        "body": type(body).__name__, "body_key": body_key(body), "labels": labels["path"],
        "labels_sha1": labels["sha1"], "frame_index": fi.tolist(), "rearing_threshold_mm": REARING_MM,
        "rearing_frames": {"labels": int(rearing(labels["keypoints"]).sum()), "fit": int(rearing(kp_fit).sum())},
        "splits": {s: int(split_mask(fi, s).sum()) for s in SPLIT_FRAMES},
        "floor_check_mm": {"lowest_label_z": float(np.nanmin(labels["keypoints"][..., 2])),
                           "median_paw_z": float(np.nanmedian(labels["keypoints"][:, [8, 12, 16, 19], 2]))},
    })
    with atomic_path(npz, ".npz") as tmp:
        np.savez(tmp, frame_index=fi, **params.to_numpy_dict())
    with atomic_path(rep_path) as tmp:
        tmp.write_text(json.dumps(report, indent=2))
    return params, fi, report


def format_report(report: Dict[str, Any]) -> str:
    """The residual table (Markdown) with the overall line, rearing counts and splits."""
    res = report["residual_mm"]
    lines = ["| keypoint | DANNCE | median (mm) | p90 (mm) | frames |", "|---|---|---:|---:|---:|"]
    for (name, r), dn in zip(res["per_keypoint"].items(), DANNCE22_NAMES):
        lines.append(f"| {name} | {dn} | {r['median']:.2f} | {r['p90']:.2f} | {r['n']} |")
    o = res["overall"]
    lines.append(f"| **all** | | **{o['median']:.2f}** | **{o['p90']:.2f}** | {o['n']} |")
    rf = report["rearing_frames"]
    lines += ["", f"mean {o['mean']:.2f} mm, max {o['max']:.2f} mm over {o['n']} visible keypoints of "
              f"{report['frames']} frames ({report['missing_keypoints']} missing); fit {report['seconds']:.0f} s; "
              f"shared scale {report['scale'][0]:.3f}",
              f"rearing (snout > {report['rearing_threshold_mm']:.0f} mm above the floor): {rf['labels']} of "
              f"{report['frames']} labelled frames ({rf['fit']} in the fit)",
              "splits by video frame: " + ", ".join(f"{k} {v}" for k, v in report["splits"].items())]
    return "\n".join(lines)


__all__ = ["DANNCE22_NAMES", "FIT_VERSION", "LABELS", "REARING_MM", "SPLIT_FRAMES", "body_key", "cache_paths",
           "dannce_poses", "format_report", "labels_path", "load_labels", "rearing", "split_mask"]
