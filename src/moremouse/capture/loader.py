"""Read a capture folder (synthetic or real) frame by frame."""

from __future__ import annotations

import os
import zipfile
from pathlib import Path
from typing import Dict, List, Optional, Sequence, Union

import numpy as np
import torch

from ..body.base import PoseParams
from ..cameras import Cameras
from ..errors import ConfigError, InputError, InputNotFoundError
from .layout import FORMAT_NAME, FORMAT_VERSION, CaptureLayout, read_json, read_png

CameraSel = Optional[Sequence[Union[int, str]]]


def read_npz(path: os.PathLike, what: str) -> Dict[str, np.ndarray]:
    """Every array of an ``.npz`` (no pickles); a truncated or corrupt file is one InputError line."""
    if not Path(path).is_file():
        raise InputNotFoundError(f"{what} not found: {path}")
    try:
        with np.load(path, allow_pickle=False) as z:
            return {k: z[k] for k in z.files}
    except (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile) as exc:
        detail = "not an npz of plain arrays" if "pickled" in str(exc) else f"{type(exc).__name__}: {exc}"
        raise InputError(f"{path}: not a readable {what} .npz ({detail})") from exc


class CaptureSequence:
    """The complete frames of one capture.

    Args:
        root: capture folder (docs/capture_format.md).
        cameras: optional subset, by name or index into the capture's cameras, in the order wanted.
        frames: optional subset of frame numbers (must be complete).
        dtype: float dtype of images / masks / params.

    ``len(seq)`` is the number of selected complete frames; ``seq.frame(i)`` reads the i-th one.
    """

    def __init__(self, root: os.PathLike, cameras: CameraSel = None, frames: Optional[Sequence[int]] = None,
                 dtype: torch.dtype = torch.float32) -> None:
        self.layout = CaptureLayout(root)
        self.root = Path(root)
        self.meta = read_json(self.layout.capture_json, "capture metadata (capture.json)")
        fmt = self.meta.get("format") if isinstance(self.meta, dict) else type(self.meta).__name__
        if fmt != FORMAT_NAME:
            raise InputError(f"{self.layout.capture_json}: not a moremouse capture (format {fmt!r})")
        if int(self.meta.get("version", 0)) > FORMAT_VERSION:
            raise InputError(f"{self.layout.capture_json}: format version {self.meta['version']} is newer than "
                             f"this reader ({FORMAT_VERSION})")
        self.dtype = dtype
        all_cams = Cameras.load(str(self.layout.cameras_json)) if self.layout.cameras_json.exists() else None
        if all_cams is None:
            raise InputNotFoundError(f"camera file not found: {self.layout.cameras_json}")
        if list(all_cams.names) != list(self.meta.get("cameras", [])):
            raise InputError(f"{self.root}: cameras.json names {all_cams.names} differ from capture.json "
                             f"{self.meta['cameras']}")
        self.cameras = all_cams[self._camera_indices(all_cams.names, cameras)]
        done = set(self.layout.marked_frames())
        if frames is None:
            self.frame_ids: List[int] = sorted(done)
        else:
            missing = [f for f in frames if f not in done]
            if missing:
                raise InputError(f"{self.root}: frames {missing[:10]} are not complete in this capture")
            self.frame_ids = [int(f) for f in frames]

    @staticmethod
    def _camera_indices(names: Sequence[str], sel: CameraSel) -> List[int]:
        if sel is None:
            return list(range(len(names)))
        out = []
        for s in sel:
            if isinstance(s, str):
                if s not in names:
                    raise ConfigError(f"unknown camera {s!r}; this capture has {list(names)}")
                out.append(list(names).index(s))
            else:
                if not -len(names) <= int(s) < len(names):
                    raise ConfigError(f"camera index {s} out of range for {len(names)} cameras")
                out.append(int(s) % len(names))
        return out

    # -- views --------------------------------------------------------------------------------
    def select(self, cameras: CameraSel = None, frames: Optional[Sequence[int]] = None) -> "CaptureSequence":
        """A view of the same capture with another camera / frame subset."""
        cams = list(self.cameras.names) if cameras is None else [
            self.cameras.names[c] if not isinstance(c, str) else c for c in cameras]
        return CaptureSequence(self.root, cams, self.frame_ids if frames is None else frames, self.dtype)

    def __len__(self) -> int:
        return len(self.frame_ids)

    @property
    def num_cameras(self) -> int:
        return len(self.cameras)

    @property
    def fps(self) -> float:
        return float(self.meta.get("fps", 0.0))

    @property
    def has_masks(self) -> bool:
        return bool(self.meta.get("has_masks"))

    def mesh(self) -> Optional[Dict[str, torch.Tensor]]:
        """faces (F,3) int64 [+ uvs (T,2), uv_faces (F,3)] from mesh.npz, or None."""
        if not self.layout.mesh_npz.exists():
            return None
        return {k: torch.as_tensor(v) for k, v in read_npz(self.layout.mesh_npz, "capture mesh").items()}

    # -- frames -------------------------------------------------------------------------------
    def __getitem__(self, i: int) -> Dict[str, object]:
        return self.frame(i)

    def frame(self, i: int) -> Dict[str, object]:
        """The i-th selected frame.

        Returns:
            dict: frame_id int; images (C,H,W,3) float in [0,1]; masks (C,H,W,1) float or None;
            params PoseParams (batch 1) or None; vertices (V,3) mm or None.
        """
        if not -len(self) <= i < len(self):
            raise IndexError(f"frame index {i} out of range for {len(self)} frames")
        fid = self.frame_ids[i]
        names = self.cameras.names
        H, W = self.cameras.height, self.cameras.width
        imgs = np.stack([read_png(self.layout.image(c, fid)) for c in names])
        if imgs.shape[1:3] != (H, W):
            raise InputError(f"{self.layout.image(names[0], fid)}: image size {imgs.shape[2]}x{imgs.shape[1]} "
                             f"differs from the cameras' {W}x{H}")
        out: Dict[str, object] = {"frame_id": fid, "images": torch.from_numpy(imgs).to(self.dtype) / 255.0,
                                  "masks": None, "params": None, "vertices": None}
        if self.has_masks:
            m = np.stack([read_png(self.layout.mask(c, fid), gray=True) for c in names])
            out["masks"] = torch.from_numpy(m).to(self.dtype).unsqueeze(-1) / 255.0
        ppath = self.layout.params(fid)
        if ppath.exists():
            d = read_npz(ppath, "capture pose parameters")
            if "theta" in d:
                out["params"] = PoseParams.from_numpy_dict(d, self.dtype)
            if "vertices" in d:
                out["vertices"] = torch.as_tensor(d["vertices"], dtype=self.dtype)
        return out
