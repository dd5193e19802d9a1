"""Cameras (OpenCV convention), calibration readers and synthetic rigs."""

from .camera import Cameras, check_calibration, distort_normalized, undistort_normalized
from .readers import read_anipose_toml, read_cameras, read_dannce_json, read_dannce_mat
from .rigs import (PAPER_FOV_DEG, PAPER_MM_TO_UNIT, PAPER_RADIUS, dannce_like_rig, look_at,
                   orthogonal_eval_rig, sphere_rig)

__all__ = [
    "Cameras", "check_calibration", "distort_normalized", "undistort_normalized", "read_anipose_toml", "read_cameras",
    "read_dannce_json", "read_dannce_mat", "PAPER_FOV_DEG", "PAPER_MM_TO_UNIT", "PAPER_RADIUS",
    "dannce_like_rig", "look_at", "orthogonal_eval_rig", "sphere_rig",
]
