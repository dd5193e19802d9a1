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
(:func:`moremouse.evaluation.real_scene.scene_cameras`; the rig's axes are kept: the animal's
heading is not estimated).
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

    def __post_init__(self) -> None:
        from dataclasses import asdict

        from ..utils.config_checks import check_config

        if self.focal not in FOCAL_MODES:
            raise ConfigError(f"camera.focal must be one of {FOCAL_MODES}, got {self.focal!r}")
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


def _calibrated(cfg: CameraConfig, size_hw: Sequence[int], centroid: Tensor) -> Tuple[Cameras, Dict[str, Any]]:
    from ..evaluation.real_scene import scene_cameras

    cam = load_calibration(cfg.calibration, cfg.view)
    h, w = size_hw
    if abs(cam.width / cam.height - w / h) > 0.02:
        raise InputError(f"the photo is {w}x{h} but camera {cfg.view!r} of {cfg.calibration} is "
                         f"{cam.width}x{cam.height} (another aspect ratio)")
    cam = cam.resized(w, h)
    K, R, t = cam.K[0].double(), cam.R[0].double(), cam.t[0].double()
    ray = R.T @ torch.linalg.solve(K, torch.tensor([float(centroid[0]), float(centroid[1]), 1.0], dtype=K.dtype))
    origin = -R.T @ t
    if abs(float(ray[2])) < 1e-9:
        raise InputError(f"camera {cfg.view!r}: the ray through the mask centroid is parallel to the floor")
    s = (cfg.subject_height_mm - float(origin[2])) / float(ray[2])
    if s <= 0:
        raise InputError(f"camera {cfg.view!r}: the mask centroid's ray does not reach z = {cfg.subject_height_mm} mm "
                         "in front of the camera")
    subject = (origin + s * ray).float()
    scene = scene_cameras(cam, subject, None, PAPER_MM_TO_UNIT)
    return scene, {"subject_mm": subject.tolist(), "distance_mm": s * float(ray.norm())}


def input_camera(cfg: CameraConfig, size_hw: Sequence[int], centroid: Tensor, extent: float, A: Tensor,
                 out_hw: Sequence[int]) -> Tuple[Cameras, Dict[str, Any]]:
    """The camera (1 view, scene frame) of the preprocessed ``out_hw`` input, and a JSON-able record.

    Args:
        size_hw: (H, W) of the source photo; centroid (2,) and extent of its mask (pixels);
        A: (3,3) the preprocessing pixel transform (output = A · source pixel).
    """
    h, w = out_hw
    if cfg.calibration:
        scene, info = _calibrated(cfg, size_hw, centroid)
        K_src, R, t = scene.K, scene.R, scene.t
        info = {"mode": "calibration", "calibration": str(cfg.calibration), "view": cfg.view, **info}
    else:
        R, t = _sphere_pose(cfg)
        K_src = source_intrinsics(cfg, size_hw, centroid, extent)
        info = {"mode": "sphere", "elevation_deg": cfg.elevation_deg, "azimuth_deg": cfg.azimuth_deg,
                "radius": cfg.radius, "focal": cfg.focal}
    K = transform_intrinsics(K_src.float(), A.float()[None])
    cam = Cameras(K, R.float(), t.float(), w, h, None, ["input"], near=0.01, far=100.0)
    info.update(K_source=K_src[0].tolist(), K=K[0].tolist(), R=cam.R[0].tolist(), t=cam.t[0].tolist(),
                frame="scene frame: z up, animal at the origin facing -y (left side +x), units of 180 mm")
    return cam, info


__all__ = ["CameraConfig", "input_camera", "source_intrinsics", "load_calibration", "TRAINING_OBJECT_EXTENT"]
