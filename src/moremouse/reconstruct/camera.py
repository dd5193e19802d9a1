"""The input camera of a photo: what a pixel-aligned / world-frame network needs beside the pixels.

Scene frame (the dense-view data's): 1 unit = 180 mm, z up, the animal at the origin,
facing -y with its left side towards +x (:mod:`moremouse.cameras.rigs`). The reconstructed mesh is
expressed in this frame.

``sphere`` (default, an uncalibrated photo): the photo is taken to come from a camera on the
dense-view sphere (``radius`` 2.22) at ``elevation_deg`` / ``azimuth_deg`` (camera centre
``radius·(cos e cos a, cos e sin a, sin e)``), looking at the origin, z up in the image. Intrinsics
of the *source* photo, then transformed by the input preprocessing exactly as in training
(``K_pre = A·K``, :func:`moremouse.data.preprocess.transform_intrinsics`):

* ``focal: extent`` (default): the principal point is the mask centroid (the camera looked at the
  animal) and the focal length makes the mask's bounding extent ``object_extent`` scene units at
  the sphere radius, so after preprocessing every photo gets the median zoom of the training
  inputs (0.8 units: the median over the embedded dense-view data, tail included);
* ``focal: fov``: the pinhole of the dense-view renders (``fov_deg`` across the photo width,
  principal point at the photo centre): exact for an input that is itself a dense-view render.

``calibration`` (a calibrated rig): ``calibration`` is a cameras file (the capture layout's
``cameras.json`` written by :meth:`Cameras.save`, or DANNCE's ``cameras.json``), ``view`` the camera
name; world in mm, z up. Its K (scaled to the photo size; lens distortion ignored) and rotation are
kept; the animal is placed where the ray through the mask centroid meets the plane
``z = subject_height_mm``, and the camera is expressed in the scene frame around that point
(:func:`moremouse.evaluation.real_scene.scene_cameras`).

``viewpoint`` says where the camera's *orientation in the animal's frame* comes from:

* ``estimate`` (default): the pose estimator's viewpoint (:mod:`moremouse.pose`) — the body's
  heading, pitch and roll relative to the camera, read off the image. Uncalibrated: the camera sits
  on the sphere in that direction. Calibrated: the body is turned in the rig so that the camera sees
  it from that direction, and with ``placement: floor`` it stands on the floor: the lowest point of
  the estimated posed body is at z = 0 and its centre on the mask-centroid ray (its height above
  the floor follows from its pose; ``placement: height`` keeps the fixed ``subject_height_mm``).
* ``given``: the camera as configured — ``elevation_deg`` / ``azimuth_deg`` on the sphere, or the
  rig's axes as the animal's (heading never estimated). The oracle protocol of the evaluations.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Dict, Optional, Sequence, Tuple

import torch
from torch import Tensor

from ..cameras import PAPER_MM_TO_UNIT, Cameras
from ..cameras.rigs import PAPER_FOV_DEG, PAPER_RADIUS, look_at
from ..data.preprocess import transform_intrinsics
from ..errors import ConfigError, InputError, InputNotFoundError

#: median bounding extent (scene units at the sphere radius) of the preprocessed training inputs
TRAINING_OBJECT_EXTENT = 0.8
FOCAL_MODES = ("extent", "fov")
VIEWPOINTS = ("estimate", "given")
PLACEMENTS = ("floor", "height")


@dataclass
class CameraConfig:
    """``camera`` node of ``configs/reconstruct.yaml`` (see the module doc)."""

    elevation_deg: float = 20.0
    azimuth_deg: float = 0.0
    radius: float = PAPER_RADIUS
    fov_deg: float = PAPER_FOV_DEG
    focal: str = "extent"
    object_extent: float = TRAINING_OBJECT_EXTENT
    calibration: Optional[str] = None
    view: Optional[str] = None
    subject_height_mm: float = 30.0
    viewpoint: str = "estimate"
    placement: str = "floor"

    def __post_init__(self) -> None:
        from dataclasses import asdict

        from ..utils.config_checks import check_config

        if self.focal not in FOCAL_MODES:
            raise ConfigError(f"camera.focal must be one of {FOCAL_MODES}, got {self.focal!r}")
        if self.viewpoint not in VIEWPOINTS:
            raise ConfigError(f"camera.viewpoint must be one of {VIEWPOINTS}, got {self.viewpoint!r}")
        if self.placement not in PLACEMENTS:
            raise ConfigError(f"camera.placement must be one of {PLACEMENTS}, got {self.placement!r}")
        check_config({"camera": asdict(self)}, ["reconstruct"])  # ranges: moremouse.utils.config_checks
        if self.calibration and not self.view:
            raise ConfigError("camera.calibration needs camera.view (the camera's name in the cameras file)")


def load_calibration(path: str, view: str) -> Cameras:
    """One camera named ``view`` from a moremouse or DANNCE ``cameras.json``."""
    import json

    from ..cameras.readers import read_dannce_json

    try:
        with open(path) as f:
            d = json.load(f)
    except FileNotFoundError:
        raise InputNotFoundError(f"camera.calibration not found: {path}") from None
    except (OSError, ValueError) as exc:
        raise InputError(f"camera.calibration {path}: not a JSON cameras file ({exc})") from None
    first = (d.get("cameras") or [{}])[0] if isinstance(d, dict) else {}
    cams = read_dannce_json(path) if "K_matlab" in first else Cameras.load(path)
    if view not in cams.names:
        raise ConfigError(f"camera.view {view!r} is not in {path}; cameras: {', '.join(cams.names)}")
    return cams[[cams.names.index(view)]]


def _sphere_pose(cfg: CameraConfig) -> Tuple[Tensor, Tensor]:
    e, a = math.radians(cfg.elevation_deg), math.radians(cfg.azimuth_deg)
    centre = cfg.radius * torch.tensor([[math.cos(e) * math.cos(a), math.cos(e) * math.sin(a), math.sin(e)]])
    return look_at(centre)


def source_intrinsics(cfg: CameraConfig, size_hw: Sequence[int], centroid: Tensor, extent: float) -> Tensor:
    """(1,3,3) K of the source photo (H, W) = ``size_hw`` for the ``sphere`` mode; ``centroid`` (2,)
    (x, y) and ``extent`` (pixels) of the mask."""
    h, w = size_hw
    if cfg.focal == "fov":
        f, c = 0.5 * w / math.tan(math.radians(cfg.fov_deg) / 2), (w / 2, h / 2)
    else:
        f, c = float(extent) * cfg.radius / cfg.object_extent, (float(centroid[0]), float(centroid[1]))
    return torch.tensor([[[f, 0.0, c[0]], [0.0, f, c[1]], [0.0, 0.0, 1.0]]])


def _centroid_ray(cam: Cameras, centroid: Tensor) -> Tuple[Tensor, Tensor]:
    """(origin (3,), unit-free direction (3,)) in world mm of the ray through pixel ``centroid``."""
    K, R, t = cam.K[0].double(), cam.R[0].double(), cam.t[0].double()
    ray = R.T @ torch.linalg.solve(K, torch.tensor([float(centroid[0]), float(centroid[1]), 1.0], dtype=K.dtype))
    return -R.T @ t, ray


def calibrated_placement(cam: Cameras, centroid: Tensor, pose: Optional[Any], placement: str = "floor",
                         subject_height_mm: float = 30.0, name: str = "input") -> Tuple[Tensor, Optional[Tensor], Dict[str, Any]]:
    """Where the animal is in a calibrated rig (world mm, z up, floor z = 0), seen by ``cam`` (1 view)
    with its mask centroid at pixel ``centroid`` (x, y).

    With a ``pose`` (:class:`moremouse.pose.infer.FramePose`) the animal's frame is turned so that the
    camera's orientation in it is the estimated viewpoint: ``M = R_estᵀ R_cam`` (world -> animal); with
    ``placement`` ``floor`` its centre lies on the centroid ray at the height where the posed body's
    lowest point touches z = 0 (``subject_height_mm`` when the ray never reaches that height in front
    of the camera; the record says so), with ``height`` at ``subject_height_mm``. Without a pose the rig's
    axes are kept (M None) at ``subject_height_mm``. Returns (centre (3,) mm, M (3,3) or None, record)."""
    origin, ray = _centroid_ray(cam, centroid)
    if abs(float(ray[2])) < 1e-9:
        raise InputError(f"camera {name!r}: the ray through the mask centroid is parallel to the floor")
    M = None
    height = float(subject_height_mm)
    info: Dict[str, Any] = {"placement": "height"}
    if pose is not None:
        M = pose.R.double().T @ cam.R[0].double()
        if placement == "floor":
            low = float((pose.vertices.double() @ M)[:, 2].min()) / PAPER_MM_TO_UNIT
            height = -low
            info["placement"] = "floor"
        info["animal_to_world"] = M.T.tolist()
    s = (height - float(origin[2])) / float(ray[2])
    if s <= 0 and info["placement"] == "floor":   # the estimated posture puts the centre above/behind the ray
        info.update(placement="height (floor height unreachable)", floor_height_mm=height)
        height = float(subject_height_mm)
        s = (height - float(origin[2])) / float(ray[2])
    if s <= 0:
        raise InputError(f"camera {name!r}: the mask centroid's ray does not reach z = {height:.1f} mm "
                         "in front of the camera")
    subject = (origin + s * ray).float()
    info.update(subject_mm=subject.tolist(), distance_mm=s * float(ray.norm()), centre_height_mm=height)
    return subject, None if M is None else M.float(), info


def _calibrated(cfg: CameraConfig, size_hw: Sequence[int], centroid: Tensor,
                pose: Optional[Any] = None) -> Tuple[Cameras, Dict[str, Any]]:
    from ..evaluation.real_scene import scene_cameras

    cam = load_calibration(cfg.calibration, cfg.view)
    h, w = size_hw
    if abs(cam.width / cam.height - w / h) > 0.02:
        raise InputError(f"the photo is {w}x{h} but camera {cfg.view!r} of {cfg.calibration} is "
                         f"{cam.width}x{cam.height} (another aspect ratio)")
    cam = cam.resized(w, h)
    subject, M, info = calibrated_placement(cam, centroid, pose, cfg.placement, cfg.subject_height_mm, cfg.view)
    return scene_cameras(cam, subject, M, PAPER_MM_TO_UNIT), info


def input_camera(cfg: CameraConfig, size_hw: Sequence[int], centroid: Tensor, extent: float, A: Tensor,
                 out_hw: Sequence[int], pose: Optional[Any] = None) -> Tuple[Cameras, Dict[str, Any]]:
    """The camera (1 view, scene frame) of the preprocessed ``out_hw`` input, and a JSON-able record.

    Args:
        size_hw: (H, W) of the source photo; centroid (2,) and extent of its mask (pixels);
        A: (3,3) the preprocessing pixel transform (output = A · source pixel);
        pose: the frame's :class:`moremouse.pose.infer.FramePose` (needed with ``viewpoint: estimate``).
    """
    h, w = out_hw
    if cfg.viewpoint == "estimate" and pose is None:
        raise ConfigError("camera.viewpoint=estimate needs the pose estimate of the frame")
    use = pose if cfg.viewpoint == "estimate" else None
    if cfg.calibration:
        scene, info = _calibrated(cfg, size_hw, centroid, use)
        K_src, R, t = scene.K, scene.R, scene.t
        info = {"mode": "calibration", "calibration": str(cfg.calibration), "view": cfg.view, **info}
    else:
        if use is not None:
            from ..pose.viewpoint import azimuth_elevation

            R = use.R.float()[None]
            t = torch.tensor([[0.0, 0.0, cfg.radius]])
            az, el = azimuth_elevation(-R[:, 2])     # the camera centre's direction
            info = {"mode": "sphere", "elevation_deg": float(el[0]), "azimuth_deg": float(az[0]), "radius": cfg.radius,
                    "focal": cfg.focal}
        else:
            R, t = _sphere_pose(cfg)
            info = {"mode": "sphere", "elevation_deg": cfg.elevation_deg, "azimuth_deg": cfg.azimuth_deg,
                    "radius": cfg.radius, "focal": cfg.focal}
        K_src = source_intrinsics(cfg, size_hw, centroid, extent)
    info["viewpoint"] = "estimate" if use is not None else "given"
    K = transform_intrinsics(K_src.float(), A.float()[None])
    cam = Cameras(K, R.float(), t.float(), w, h, None, ["input"], near=0.01, far=100.0)
    info.update(K_source=K_src[0].tolist(), K=K[0].tolist(), R=cam.R[0].tolist(), t=cam.t[0].tolist(),
                frame="scene frame: z up, animal at the origin facing -y (left side +x), units of 180 mm")
    return cam, info


__all__ = ["CameraConfig", "input_camera", "calibrated_placement", "source_intrinsics", "load_calibration", "TRAINING_OBJECT_EXTENT"]
