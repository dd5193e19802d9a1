"""Where each frame's mask comes from: ``mask=`` a file, a folder, a segmenter key, or null.

* null (default): the image's own alpha channel when it has one, else the default segmenter of
  the input kind (``segmenter.image``, ``grabcut``, for an image or a folder; ``segmenter.video``,
  ``median_background``, for a video);
* a file: that mask for every frame; a folder: the mask whose file stem is the frame's (a video's
  frames are named ``frame_000123``);
* a registered ``segmenter`` key (``moremouse-list segmenter``), built with ``segmenter.options``.

Checks on every mask: the size must be the image's and some pixel must exceed 0.5; a frame that
fails either is recorded as failed.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Dict, Optional, Tuple

import numpy as np

from ..errors import ConfigError, InputError
from .config import SegmenterConfig
from .inputs import Frame, InputSet, MaskFolder, read_mask


def build_segmenter(key: str, options: Dict[str, Any]):
    """A registered segmenter, its keyword arguments checked (one-line error)."""
    from ..registry import REGISTRY

    cls = REGISTRY.find("segmenter", key)
    try:
        return cls(**options)
    except TypeError as exc:
        raise ConfigError(f"segmenter {key!r}: bad segmenter.options {options}: {exc}") from None


class MaskSource:
    """Resolves ``mask`` once (see the module doc); ``mask_for(frame, rgb, alpha)`` -> (mask (H,W)
    float32, where it came from)."""

    def __init__(self, spec: Optional[str], inputs: InputSet, seg: SegmenterConfig):
        from ..registry import REGISTRY

        self.file = self.folder = None
        self.segmenter, self.key, self.inputs, self.seg = None, None, inputs, seg
        if spec is None:
            self.mode = "auto"
            self.key = seg.video if inputs.kind == "video" else seg.image
        elif Path(spec).expanduser().is_file():
            self.mode, self.file = "file", Path(spec).expanduser()
            self.file_mask = read_mask(self.file)
        elif Path(spec).expanduser().is_dir():
            self.mode, self.folder = "folder", MaskFolder(Path(spec).expanduser())
        elif spec in REGISTRY.keys("segmenter"):
            self.mode, self.key = "segmenter", spec
        else:
            raise ConfigError(f"mask={spec!r} is not a file, a folder, nor a segmenter key "
                              f"({', '.join(REGISTRY.keys('segmenter'))})")

    def describe(self) -> Dict[str, Any]:
        """What the run record stores (so a resumed run uses the same masks)."""
        if self.mode == "file":
            return {"mode": "file", "path": str(self.file.resolve())}
        if self.mode == "folder":
            return {"mode": "folder", "path": str(self.folder.folder.resolve())}
        return {"mode": self.mode, "segmenter": self.key, "options": dict(self.seg.options)}

    def _ensure_segmenter(self):
        """Build (and, for a background model, fit over every frame) on first use."""
        if self.segmenter is None:
            seg = build_segmenter(self.key, dict(self.seg.options))
            if getattr(seg, "needs_sequence", False):
                seg.fit(self.inputs.pixels())
            self.segmenter = seg
        return self.segmenter

    def prepare(self) -> None:
        """Build the segmenter up front when every frame needs it (errors before any frame runs)."""
        if self.mode == "segmenter" or (self.mode == "auto" and self.inputs.kind == "video"):
            self._ensure_segmenter()

    def mask_for(self, frame: Frame, rgb: np.ndarray, alpha: Optional[np.ndarray]) -> Tuple[np.ndarray, str]:
        if self.mode == "file":
            mask, src = self.file_mask, str(self.file)
        elif self.mode == "folder":
            path = self.folder.find(frame)
            mask, src = read_mask(path), str(path)
        elif self.mode == "auto" and alpha is not None:
            mask, src = alpha, "alpha channel"
        else:
            mask, src = np.asarray(self._ensure_segmenter()(rgb), np.float32), f"segmenter {self.key}"
        check_mask(mask, rgb, src)
        return mask, src


def check_mask(mask: np.ndarray, rgb: np.ndarray, src: str) -> None:
    """InputError when ``mask`` (H,W) does not fit ``rgb`` (H,W,3) or is empty."""
    if mask.shape[:2] != rgb.shape[:2]:
        raise InputError(f"mask size mismatch: the mask ({src}) is {mask.shape[1]}x{mask.shape[0]}, "
                         f"the image {rgb.shape[1]}x{rgb.shape[0]}")
    if not (mask > 0.5).any():
        raise InputError(f"empty mask ({src}): no pixel above 0.5")


__all__ = ["MaskSource", "build_segmenter", "check_mask"]
