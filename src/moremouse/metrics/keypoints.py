"""3D keypoint errors: MPJPE, Procrustes-aligned MPJPE and the per-group breakdown (MOUSE22 groups).

All functions take keypoints as (..., K, 3) arrays in one unit (the caller converts to mm) and
ignore keypoints whose ground truth is NaN (DANNCE labels miss some)."""

from __future__ import annotations

from typing import Dict, Sequence

import numpy as np

from ..body.keypoints import MOUSE22_NAMES

#: MOUSE22 keypoint groups of the pose tables (indices into MOUSE22_NAMES)
KEYPOINT_GROUPS: Dict[str, tuple] = {
    "head": (0, 1, 2),                       # ear tips, nose
    "spine": (3, 4, 5),                      # neck, body middle, tail root
    "tail": (6, 7),                          # tail middle, tail end
    "limbs": tuple(range(8, 22)),            # paws, elbows, shoulders, feet, knees, hips
}


def _check(pred: np.ndarray, gt: np.ndarray) -> None:
    if pred.shape != gt.shape or pred.shape[-1] != 3:
        raise ValueError(f"keypoints must be matching (..., K, 3) arrays, got {pred.shape} and {gt.shape}")


def procrustes_align(pred: np.ndarray, gt: np.ndarray, scale: bool = True) -> np.ndarray:
    """``pred`` (K,3) moved onto ``gt`` (K,3) by the similarity (rotation, translation and, with
    ``scale``, a uniform scale) that minimises the squared error over the keypoints present in
    both (Umeyama). NaN rows of ``gt`` are ignored and stay NaN in the output."""
    _check(pred, gt)
    ok = np.isfinite(gt).all(-1) & np.isfinite(pred).all(-1)
    out = np.full_like(pred, np.nan, dtype=np.float64)
    if ok.sum() < 3:
        return out
    P, G = pred[ok].astype(np.float64), gt[ok].astype(np.float64)
    mp, mg = P.mean(0), G.mean(0)
    Pc, Gc = P - mp, G - mg
    U, S, Vt = np.linalg.svd(Gc.T @ Pc)
    D = np.eye(3)
    D[2, 2] = np.sign(np.linalg.det(U @ Vt)) or 1.0
    R = U @ D @ Vt
    s = float((S * np.diag(D)).sum() / max((Pc ** 2).sum(), 1e-12)) if scale else 1.0
    aligned = s * (pred.astype(np.float64) - mp) @ R.T + mg
    out[np.isfinite(pred).all(-1)] = aligned[np.isfinite(pred).all(-1)]
    return out


def joint_errors(pred: np.ndarray, gt: np.ndarray, aligned: bool = False) -> np.ndarray:
    """(N, K) per-keypoint Euclidean errors of (N,K,3) predictions (NaN where the truth is
    missing); ``aligned`` = after :func:`procrustes_align` per sample (PA-MPJPE)."""
    pred, gt = np.asarray(pred, np.float64), np.asarray(gt, np.float64)
    _check(pred, gt)
    if aligned:
        pred = np.stack([procrustes_align(p, g) for p, g in zip(pred, gt)])
    return np.linalg.norm(pred - gt, axis=-1)


def group_means(errors: np.ndarray, groups: Dict[str, Sequence[int]] = KEYPOINT_GROUPS) -> Dict[str, np.ndarray]:
    """{"all": (N,), group: (N,)} per-sample mean error over the (present) keypoints of each group."""
    errors = np.asarray(errors, np.float64)
    if errors.shape[-1] != len(MOUSE22_NAMES):
        raise ValueError(f"expected errors over the {len(MOUSE22_NAMES)} MOUSE22 keypoints, got {errors.shape}")
    out = {"all": np.nanmean(errors, axis=-1)}
    for name, idx in groups.items():
        out[name] = np.nanmean(errors[:, list(idx)], axis=-1)
    return out


__all__ = ["KEYPOINT_GROUPS", "procrustes_align", "joint_errors", "group_means"]
