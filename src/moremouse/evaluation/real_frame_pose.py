"""Real frame 0 placed by the pose estimate instead of the MAMMAL fit (issue #20 §6).

For each of the six views k as the input: the pose estimator reads view k (tile + fit mask) and
gives the input camera's viewpoint in the animal's frame and the posed body. The animal is then
placed in the calibrated rig from that estimate alone — turned so that camera k sees it from the
estimated direction, standing on the floor (its lowest posed-body point at z = 0) on the ray
through the mask centroid (:func:`moremouse.reconstruct.camera.calibrated_placement`) — and

* its 22 keypoints (world mm) are compared with the 22 keypoints of the MAMMAL fit (MAMMAL's
  regressor on Ψ fitted to the fit mesh, :func:`moremouse.capture.real_pose.frame0_pose`);
* they are reprojected into the other five cameras and compared in pixels (full-resolution pixels
  of the 1152×1024 camera; the tiles are 0.556× that);
* the network's reconstruction from view k is rendered in the other five cameras placed by the
  estimate and scored by mask IoU against the fit masks, beside the same network placed by the
  fit (the oracle of :mod:`moremouse.evaluation.real_frame`);
* the viewpoint error: the angle between the estimated camera-k orientation and the one the fit
  placement gives (the fit's heading + pitch frame, ``canonical``).
"""

from __future__ import annotations

from typing import Any, Dict, List, Optional

import numpy as np
import torch

from ..cameras import PAPER_MM_TO_UNIT, Cameras
from ..metrics import mask_iou
from .real_frame import model_input
from .real_scene import RealFrame, scene_cameras


def fit_keypoints_mm(assets_root: Optional[str] = None) -> np.ndarray:
    """(22,3) MOUSE22 keypoints of the frame-0 MAMMAL fit, DANNCE world mm."""
    from ..capture.real_pose import DEFAULT_BODY, frame0_pose
    from ..registry import build_from_cfg

    params, _ = frame0_pose(assets_root)
    body = build_from_cfg("body", DEFAULT_BODY)
    with torch.no_grad():
        return body(params).keypoints[0].double().numpy()


def _project(cams: Cameras, X: np.ndarray) -> np.ndarray:
    """(C,P,2) pixels of world points X (P,3) in cameras (no distortion)."""
    Xt = torch.as_tensor(X, dtype=torch.float64)
    R, t, K = cams.R.double(), cams.t.double(), cams.K.double()
    Xc = torch.einsum("cij,pj->cpi", R, Xt) + t[:, None]
    uv = torch.einsum("cij,cpj->cpi", K, Xc)
    return (uv[..., :2] / uv[..., 2:]).numpy()


def evaluate_estimated_placement(method: Any, estimator: Any, frame: RealFrame, settings: Dict[str, Any],
                                 render_scale: float, mask_input: bool, keypoints_mm: np.ndarray,
                                 oracle: Optional[Dict[str, Any]] = None) -> Dict[str, Any]:
    """Per input view: viewpoint error, keypoint error (mm), reprojection error (px) and the IoU in
    the other five cameras of ``method`` placed by the estimate (and, from ``oracle`` — the
    :func:`moremouse.evaluation.real_frame.evaluate_real_frame` result — placed by the fit)."""
    from ..pose.infer import estimate_pose
    from ..pose.viewpoint import angle_between
    from ..reconstruct.camera import calibrated_placement

    cams_mm = frame.cameras_mm
    w = max(8, round(cams_mm.width * render_scale))
    h = max(8, round(cams_mm.height * render_scale))
    fit = frame.fit_masks(w, h)
    bg = torch.tensor(settings["background"], dtype=torch.float32)
    full_scale = 1152.0 / cams_mm.width      # the DANNCE cameras' full resolution
    rows: List[Dict[str, Any]] = []
    for k in range(len(cams_mm)):
        pose = estimate_pose(estimator, frame.images[k], frame.masks[k], bg)
        ys, xs = torch.nonzero(frame.masks[k][..., 0] > 0.5, as_tuple=True)
        centroid = torch.stack([xs.float().mean() + 0.5, ys.float().mean() + 0.5])
        subject, M, info = calibrated_placement(cams_mm[[k]], centroid, pose, "floor", 30.0)
        scene = scene_cameras(cams_mm, subject, M, PAPER_MM_TO_UNIT)
        kp_world = (pose.keypoints.double().numpy() / PAPER_MM_TO_UNIT) @ M.double().numpy() + subject.double().numpy()
        err = np.linalg.norm(kp_world - keypoints_mm, axis=-1)
        others = [i for i in range(len(cams_mm)) if i != k]
        px = np.linalg.norm(_project(cams_mm[others], kp_world) - _project(cams_mm[others], keypoints_mm), axis=-1)
        rgb, m, _, A = model_input(frame, k, settings, mask_input)
        from ..data.preprocess import transform_intrinsics

        in_cam = Cameras(transform_intrinsics(scene.K[k:k + 1], A), scene.R[k:k + 1], scene.t[k:k + 1],
                         int(settings["input_size"][1]), int(settings["input_size"][0]), None, [scene.names[k]],
                         scene.near, scene.far)
        pred = method.predict(rgb, m, scene.resized(w, h), input_camera=in_cam)
        iou = mask_iou(pred["mask"], fit).tolist()
        row = {"input_view": k, "camera": cams_mm.names[k],
               "viewpoint_error_deg": float(angle_between(pose.R[None].double(), frame.cameras.R[k:k + 1].double())[0]),
               "direction_confidence": pose.direction_confidence,
               "centre_height_mm": info["centre_height_mm"], "subject_mm": subject.tolist(),
               "keypoint_error_mm": {"median": float(np.median(err)), "mean": float(err.mean()),
                                     "per_keypoint": err.tolist()},
               "reprojection_error_px": {"median": float(np.median(px)) * full_scale,
                                         "mean": float(px.mean()) * full_scale},
               "iou_input_cam": iou[k], "iou_other_cams": float(np.mean([iou[i] for i in others]))}
        if oracle is not None:
            o = oracle["views"][k]
            row["oracle_iou_input_cam"] = o["iou_input_cam"]
            row["oracle_iou_other_cams"] = o["iou_other_cams"]["mean"]
        rows.append(row)
    summ = {key: float(np.mean([r[key] for r in rows])) for key in
            ("viewpoint_error_deg", "iou_input_cam", "iou_other_cams")}
    summ["median_keypoint_error_mm"] = float(np.median([r["keypoint_error_mm"]["median"] for r in rows]))
    summ["median_reprojection_error_px"] = float(np.median([r["reprojection_error_px"]["median"] for r in rows]))
    if oracle is not None:
        summ["oracle_iou_other_cams"] = float(np.mean([r["oracle_iou_other_cams"] for r in rows]))
        summ["iou_other_cams_minus_oracle"] = summ["iou_other_cams"] - summ["oracle_iou_other_cams"]
    return {"views": rows, "summary": summ, "render_size": [h, w]}


def markdown(res: Dict[str, Any]) -> str:
    lines = ["| input view | viewpoint error (°) | keypoints median (mm) | reprojection median (px) | IoU input | "
             "IoU other 5 | IoU other 5, fit placement (oracle) |", "|---|---|---|---|---|---|---|"]
    for r in res["views"]:
        lines.append(f"| {r['camera']} | {r['viewpoint_error_deg']:.1f} | {r['keypoint_error_mm']['median']:.1f} | "
                     f"{r['reprojection_error_px']['median']:.1f} | {r['iou_input_cam']:.3f} | "
                     f"{r['iou_other_cams']:.3f} | {r.get('oracle_iou_other_cams', float('nan')):.3f} |")
    s = res["summary"]
    lines.append(f"\nmean viewpoint error {s['viewpoint_error_deg']:.1f}°, median keypoint error "
                 f"{s['median_keypoint_error_mm']:.1f} mm, median reprojection {s['median_reprojection_error_px']:.1f} px, "
                 f"IoU other five {s['iou_other_cams']:.3f}"
                 + (f" (oracle {s['oracle_iou_other_cams']:.3f}, Δ {s['iou_other_cams_minus_oracle']:+.3f})"
                    if "oracle_iou_other_cams" in s else ""))
    return "\n".join(lines)


__all__ = ["evaluate_estimated_placement", "fit_keypoints_mm", "markdown"]
