"""The on-disk capture layout (docs/capture_format.md) and its atomic file I/O.

One folder per capture, shared by synthetic renders and real recordings::

    CAPTURE/capture.json                 metadata (format, version, fps, cameras, size, units, ...)
    CAPTURE/cameras.json                 Cameras.save format, world in mm
    CAPTURE/mesh.npz                     optional: faces (F,3) [+ uvs (T,2), uv_faces (F,3)]
    CAPTURE/images/<cam>/<frame:06d>.png RGB
    CAPTURE/masks/<cam>/<frame:06d>.png  8-bit foreground mask (255 = mouse)
    CAPTURE/params/<frame:06d>.npz       pose parameters Ψ (batch 1) and/or vertices (V,3) mm
    CAPTURE/done/<frame:06d>             completion marker, written after every other file of the frame
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Dict, Iterable, List, Optional, Sequence

import numpy as np

from ..utils.files import read_json as _read_json
from ..utils.files import write_json  # noqa: F401  (re-exported: the capture writer writes capture.json)
from ..utils.images import read_image_uint8, save_png
from ..utils.paths import atomic_path

FORMAT_NAME = "moremouse-capture"
FORMAT_VERSION = 1
CAPTURE_JSON = "capture.json"
CAMERAS_JSON = "cameras.json"
MESH_NPZ = "mesh.npz"
PREVIEW_PNG = "preview.png"
#: Sub-folders holding per-frame files (temp leftovers of a killed run are swept from these).
FRAME_DIRS = ("images", "masks", "params", "done")


def _top_file(name: str) -> property:
    """Read-only ``CaptureLayout`` attribute: path of the top-level file ``name``."""
    return property(lambda self: self.root / name, doc=f"CAPTURE/{name}")


class CaptureLayout:
    """Paths inside one capture folder. Pure path logic, no I/O."""

    capture_json = _top_file(CAPTURE_JSON)
    cameras_json = _top_file(CAMERAS_JSON)
    mesh_npz = _top_file(MESH_NPZ)
    preview_png = _top_file(PREVIEW_PNG)

    def __init__(self, root: os.PathLike) -> None:
        self.root = Path(root)

    def image(self, cam: str, frame: int) -> Path:
        return self.root / "images" / cam / f"{frame:06d}.png"

    def mask(self, cam: str, frame: int) -> Path:
        return self.root / "masks" / cam / f"{frame:06d}.png"

    def params(self, frame: int) -> Path:
        return self.root / "params" / f"{frame:06d}.npz"

    def marker(self, frame: int) -> Path:
        return self.root / "done" / f"{frame:06d}"

    def frame_files(self, frame: int, cams: Sequence[str], masks: bool, params: bool) -> List[Path]:
        """Every file a complete frame must have (the marker excluded)."""
        files = [self.image(c, frame) for c in cams]
        if masks:
            files += [self.mask(c, frame) for c in cams]
        if params:
            files.append(self.params(frame))
        return files

    def marked_frames(self) -> List[int]:
        """Frame numbers that have a completion marker, sorted."""
        d = self.root / "done"
        if not d.is_dir():
            return []
        return sorted(int(p.name) for p in d.iterdir() if p.name.isdigit())

    def sweep_temp(self) -> int:
        """Delete temp files a killed run left behind (``atomic_path`` names them ``.<name>.*``)."""
        n = 0
        for sub in FRAME_DIRS:
            base = self.root / sub
            if not base.is_dir():
                continue
            for dirpath, _, names in os.walk(base):
                for name in names:
                    if name.startswith("."):
                        os.unlink(os.path.join(dirpath, name))
                        n += 1
        for top in (CAPTURE_JSON, CAMERAS_JSON, MESH_NPZ, PREVIEW_PNG):  # only our own temp names
            for p in self.root.glob(f".{top}.*"):
                if p.is_file():
                    p.unlink()
                    n += 1
        return n


# -- atomic writers ---------------------------------------------------------------------------
#: PNG compression of per-frame capture images and masks (level 1: much faster, slightly larger).
PNG_COMPRESS_LEVEL = 1


def write_png(path: os.PathLike, img: np.ndarray) -> None:
    """Write (H,W,3) RGB or (H,W)/(H,W,1) gray, uint8 or float in [0,1], atomically."""
    save_png(path, img, keep_gray=True, compress_level=PNG_COMPRESS_LEVEL)


def write_npz(path: os.PathLike, arrays: Dict[str, np.ndarray]) -> None:
    with atomic_path(path, ".npz") as tmp:
        with open(tmp, "wb") as f:  # a file object stops numpy from renaming the temp file
            np.savez(f, **arrays)


def touch_marker(path: os.PathLike, payload: str = "") -> None:
    with atomic_path(path, ".tmp") as tmp:
        tmp.write_text(payload)


# -- readers ----------------------------------------------------------------------------------
def read_png(path: os.PathLike, gray: bool = False) -> np.ndarray:
    """(H,W,3) RGB or (H,W) gray uint8 (a 16-bit image is rounded from its full depth, not clipped)."""
    img = read_image_uint8(path, "capture mask" if gray else "capture image", channels=1 if gray else 3)
    return img[..., 0] if gray else img


def read_json(path: os.PathLike, what: str) -> dict:
    return _read_json(path, what)


def frame_ranges(frames: Iterable[int]) -> List[List[int]]:
    """[0,1,2,5,6] -> [[0,2],[5,6]] (inclusive ranges, compact for 18000 frames)."""
    out: List[List[int]] = []
    for f in sorted(set(int(x) for x in frames)):
        if out and f == out[-1][1] + 1:
            out[-1][1] = f
        else:
            out.append([f, f])
    return out


def expand_ranges(ranges: Optional[Iterable[Sequence[int]]]) -> List[int]:
    return [f for a, b in (ranges or []) for f in range(int(a), int(b) + 1)]
