"""Resumable, crash-safe writer for the capture layout.

Every file goes to a temp name first and is renamed into place; a frame's marker
(``done/<frame>``) is written only after all its files, so a killed run never leaves a frame
that looks complete but is not. Re-opening the same folder with the same settings resumes.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Dict, List, Optional, Sequence

import numpy as np
import torch

from ..cameras import Cameras
from ..errors import ConfigError, RunDirError
from ..utils.output_folders import canonical, differing_keys, refuse_other_settings, writable_folder
from .layout import (FORMAT_NAME, FORMAT_VERSION, CaptureLayout, frame_ranges, read_json, touch_marker,
                     write_json, write_npz, write_png)


def _np(x) -> np.ndarray:
    return x.detach().cpu().numpy() if isinstance(x, torch.Tensor) else np.asarray(x)


_canon = canonical


def ensure_writable_dir(root: os.PathLike) -> Path:
    """Create ``root`` and check that files can be created in it (clear error otherwise:
    :func:`moremouse.utils.output_folders.writable_folder`)."""
    return writable_folder(root, "capture output folder", create=True)


class CaptureWriter:
    """Write one capture folder.

    Args:
        root: the capture folder (created).
        cameras: the C cameras the images are seen by (their names are the image sub-folders).
        meta: capture.json fields (fps, source, body, ...); ``num_frames`` is required.
        settings: everything that determines the content; resuming with other settings is refused.
        masks, params: whether each frame has masks / a params file.
        mesh: optional dict for mesh.npz (faces (F,3), uvs (T,2), uv_faces (F,3)).
    """

    def __init__(self, root: os.PathLike, cameras: Cameras, meta: dict, settings: Optional[dict] = None,
                 masks: bool = True, params: bool = True, mesh: Optional[Dict[str, np.ndarray]] = None) -> None:
        if int(meta.get("num_frames", 0)) <= 0:
            raise ConfigError(f"num_frames must be > 0, got {meta.get('num_frames')}")
        self.layout = CaptureLayout(ensure_writable_dir(root))
        self.cameras = cameras
        self.cam_names: List[str] = list(cameras.names)
        self.has_masks, self.has_params = bool(masks), bool(params)
        self.settings = json.loads(_canon(settings or {}))
        self.meta = {
            "format": FORMAT_NAME, "version": FORMAT_VERSION, "units": "mm", "image_ext": "png",
            "cameras": self.cam_names, "width": cameras.width, "height": cameras.height,
            "has_masks": self.has_masks, "has_params": self.has_params, **meta,
            "num_frames": int(meta["num_frames"]), "settings": self.settings,
        }
        self.layout.sweep_temp()
        if self.layout.capture_json.exists():
            self._check_resume()
        else:
            cameras.save(str(self.layout.cameras_json))
            if mesh is not None:
                write_npz(self.layout.mesh_npz, {k: _np(v) for k, v in mesh.items()})
            self.write_summary()

    @property
    def num_frames(self) -> int:
        return self.meta["num_frames"]

    def _check_resume(self) -> None:
        old = read_json(self.layout.capture_json, "capture metadata")
        if old.get("format") != FORMAT_NAME:
            raise RunDirError(f"{self.layout.root} already holds something that is not a moremouse capture "
                              f"({self.layout.capture_json}); choose an empty output folder")
        keys = ("settings", "cameras", "width", "height", "num_frames", "has_masks", "has_params")
        refuse_other_settings(self.layout.root, "capture", differing_keys(old, self.meta, keys))
        if not self.layout.cameras_json.exists():
            self.cameras.save(str(self.layout.cameras_json))

    # -- frames -------------------------------------------------------------------------------
    def frame_files(self, frame: int) -> List[Path]:
        return self.layout.frame_files(frame, self.cam_names, self.has_masks, self.has_params)

    def is_complete(self, frame: int) -> bool:
        """Marker present *and* every file of the frame still there."""
        return self.layout.marker(frame).exists() and all(p.exists() for p in self.frame_files(frame))

    def pending(self, frames: Optional[Sequence[int]] = None) -> List[int]:
        frames = range(self.num_frames) if frames is None else frames
        return [f for f in frames if not self.is_complete(f)]

    def write_frame(self, frame: int, images, masks=None, params: Optional[Dict[str, np.ndarray]] = None) -> None:
        """Write one frame.

        Args:
            images: (C,H,W,3) float in [0,1] or uint8, in camera order.
            masks: (C,H,W,1) or (C,H,W) in [0,1] (required when the capture has masks).
            params: arrays for the params npz (e.g. ``PoseParams.to_numpy_dict()``, ``vertices``).
        """
        if not 0 <= frame < self.num_frames:
            raise ValueError(f"frame {frame} outside 0..{self.num_frames - 1}")
        images = _np(images)
        C, H, W = len(self.cam_names), self.cameras.height, self.cameras.width
        if images.shape != (C, H, W, 3):
            raise ValueError(f"frame {frame}: images must be (C,H,W,3) = {(C, H, W, 3)}, got {images.shape}")
        if self.has_masks:
            if masks is None:
                raise ValueError(f"frame {frame}: this capture stores masks, none given")
            masks = _np(masks).reshape(C, H, W)
        if self.has_params and not params:
            raise ValueError(f"frame {frame}: this capture stores params, none given")
        marker = self.layout.marker(frame)
        if marker.exists():  # re-rendering an incomplete frame: unmark it before touching files
            marker.unlink()
        for c, name in enumerate(self.cam_names):
            write_png(self.layout.image(name, frame), images[c])
            if self.has_masks:
                write_png(self.layout.mask(name, frame), masks[c])
        if self.has_params:
            write_npz(self.layout.params(frame), {k: _np(v) for k, v in params.items()})
        touch_marker(marker)

    def write_summary(self, **extra) -> None:
        """Rewrite capture.json with the current list of complete frames (+ extra fields)."""
        self.meta.update(extra)
        done = [f for f in self.layout.marked_frames() if f < self.num_frames]
        self.meta["complete_frames"] = frame_ranges(done)
        self.meta["num_complete"] = len(done)
        write_json(self.layout.capture_json, self.meta)
