"""Inputs of ``moremouse-reconstruct``: one image, a folder of images, or a video; masks from a
file, a folder (matched by file stem) or the image's own alpha channel.

Pixels are numpy ``uint8`` RGB (H,W,3); masks float32 (H,W) in [0,1]. Image files are decoded by
the project's one decoder (:func:`moremouse.utils.images.decode_image`, with the EXIF orientation
applied): grayscale images (L, I;16, 1-bit, ...) are converted to RGB by repeating the gray
channel (16-bit ones scaled from their full range); palette and LA images become RGB(A); an RGBA
image keeps its alpha, which is used as the mask when none is given. Videos are decoded with
imageio (its ffmpeg plugin, from the ``imageio-ffmpeg`` package).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from fnmatch import fnmatch
from pathlib import Path
from typing import Dict, Iterator, List, Optional, Tuple

import numpy as np

from ..errors import ConfigError, InputError, InputNotFoundError
from ..utils.images import decode_image, image_read_error, to_uint8

IMAGE_EXTS = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp")
VIDEO_EXTS = (".mp4", ".avi", ".mov", ".mkv", ".webm", ".m4v", ".mpg", ".mpeg", ".wmv")


@dataclass
class Frame:
    """One input frame: ``name`` (its output folder), ``source`` (file, or ``video#index``), the image
    file (None for a video frame, whose pixels are already decoded) and decode notes."""

    name: str
    source: str
    index: int
    path: Optional[Path] = None
    pixels: Optional[np.ndarray] = None
    notes: Dict[str, str] = field(default_factory=dict)

    def load(self) -> Tuple[np.ndarray, Optional[np.ndarray]]:
        """(rgb (H,W,3) uint8, alpha (H,W) float32 or None); InputError when unreadable."""
        if self.pixels is not None:
            return self.pixels, None
        rgb, alpha, notes = read_photo(self.path)
        self.notes.update(notes)
        return rgb, alpha


def _to_uint8(a: np.ndarray) -> np.ndarray:
    if a.dtype == np.uint8:
        return a
    if a.dtype == bool:
        return a.astype(np.uint8) * 255
    if np.issubdtype(a.dtype, np.floating):
        return (np.clip(a, 0, 1) * 255 + 0.5).astype(np.uint8)
    top = 65535.0 if a.max(initial=0) > 255 else 255.0
    return (np.clip(a.astype(np.float64) / top, 0, 1) * 255 + 0.5).astype(np.uint8)


def _sentences(text: str, limit: int = 300) -> str:
    """``text`` on one line, cut at a sentence or word end (never mid-word) when longer than ``limit``."""
    text = " ".join(str(text).split())
    if len(text) <= limit:
        return text
    cut = text[:limit]
    end = max(cut.rfind(". "), cut.rfind("; "))
    return (cut[:end + 1] if end > limit // 3 else cut.rsplit(" ", 1)[0] + " ...").strip()


#: PIL modes of single-channel images (read as RGB by repeating the channel)
GRAY_MODES = ("1", "L", "I", "I;16", "I;16B", "I;16L", "F")


def read_photo(path: Path) -> Tuple[np.ndarray, Optional[np.ndarray], Dict[str, str]]:
    """(rgb (H,W,3) uint8, alpha (H,W) float32 or None when fully opaque, notes ``{"mode": PIL mode,
    "converted": what was converted}``) of an input image file (see module doc)."""
    arr, mode = decode_image(path, "image", orient=True)
    notes = {"mode": mode}
    if mode in GRAY_MODES:
        notes["converted"] = "grayscale to RGB"
    elif mode not in ("RGB", "RGBA", "RGBa", "P", "PA", "LA"):
        notes["converted"] = f"{mode} to RGB"
    alpha = arr[..., -1] if arr.shape[-1] in (2, 4) else None
    rgb = arr[..., :3] if arr.shape[-1] >= 3 else np.repeat(arr[..., :1], 3, -1)
    if alpha is not None and alpha.min() >= 1.0:
        alpha = None
    return np.ascontiguousarray(to_uint8(rgb, rgb=False)), alpha, notes


def read_mask(path: Path) -> np.ndarray:
    """(H,W) float32 in [0,1] from a mask image: its alpha when it has a non-trivial one, else its
    gray level; a 0/1-valued 8-bit mask (label image) counts as 0/255."""
    from PIL import Image, UnidentifiedImageError

    try:
        with Image.open(path) as im:
            im.load()
            if im.mode in ("RGBA", "LA", "PA") and np.asarray(im.getchannel("A")).min() < 255:
                a = np.asarray(im.getchannel("A"))
            else:
                a = np.asarray(im if im.mode in ("I", "I;16", "F", "1") else im.convert("L"))
    except (OSError, UnidentifiedImageError, ValueError, SyntaxError, Image.DecompressionBombError) as exc:
        raise image_read_error("mask", str(path), exc) from None
    if a.dtype == np.uint8 and a.max(initial=0) == 1:
        a = a * 255
    return _to_uint8(a).astype(np.float32) / 255.0


def _images_in(folder: Path, pattern: Optional[str]) -> List[Path]:
    files = [p for p in sorted(folder.iterdir()) if p.is_file() and p.suffix.lower() in IMAGE_EXTS
             and not p.name.startswith(".") and (pattern is None or fnmatch(p.name, pattern))]
    return files


def _names(paths: List[Path]) -> List[str]:
    """Output names: the file stems, with the extension appended where two files share a stem."""
    stems = [p.stem for p in paths]
    return [s if stems.count(s) == 1 else f"{s}_{p.suffix.lstrip('.').lower()}" for s, p in zip(stems, paths)]


class InputSet:
    """The frames of ``input`` (a file or a folder), every ``stride``-th, at most ``max_frames``.

    ``kind``: ``image`` | ``folder`` | ``video``; iterating yields :class:`Frame` s (a video is
    decoded while iterating); ``total`` is the number of frames when known (else None)."""

    def __init__(self, input: str, pattern: Optional[str] = None, stride: int = 1, max_frames: Optional[int] = None):
        if not input:
            raise ConfigError("give input=PATH: an image, a folder of images, or a video")
        self.path = Path(input).expanduser()
        from ..utils.config_checks import check_config

        check_config({"stride": stride, "max_frames": max_frames}, ["reconstruct"])
        self.stride, self.max_frames = int(stride), None if max_frames is None else int(max_frames)
        if not self.path.exists():
            raise InputNotFoundError(f"input not found: {self.path}")
        self.files: List[Path] = []
        if self.path.is_dir():
            self.kind = "folder"
            self.files = _images_in(self.path, pattern)[:: self.stride][: self.max_frames]
            if not self.files:
                raise InputError(f"no images ({', '.join(IMAGE_EXTS)}) in {self.path}"
                                 + (f" matching {pattern!r}" if pattern else ""))
        elif self.path.suffix.lower() in VIDEO_EXTS:
            self.kind = "video"
        elif self.path.suffix.lower() in IMAGE_EXTS:
            self.kind, self.files = "image", [self.path]
        else:
            raise InputError(f"input {self.path}: not an image ({', '.join(IMAGE_EXTS)}) nor a video "
                             f"({', '.join(VIDEO_EXTS)})")

    @property
    def total(self) -> Optional[int]:
        if self.kind != "video":
            return len(self.files)
        n = video_length(self.path)
        if n is None:
            return None
        n = math.ceil(n / self.stride)
        return n if self.max_frames is None else min(n, self.max_frames)

    def __iter__(self) -> Iterator[Frame]:
        if self.kind != "video":
            for i, (p, name) in enumerate(zip(self.files, _names(self.files))):
                yield Frame(name, str(p), i, path=p)
            return
        count = 0
        for i, px in enumerate(iter_video(self.path)):
            if i % self.stride:
                continue
            if self.max_frames is not None and count >= self.max_frames:
                return
            count += 1
            yield Frame(f"frame_{i:06d}", f"{self.path}#{i}", i, pixels=px)

    def pixels(self) -> Iterator[np.ndarray]:
        """The RGB pixels of every readable frame in order (a background model's ``fit``)."""
        for fr in self:
            try:
                yield fr.load()[0]
            except InputError:
                continue


#: lines of ffmpeg's start-up banner (version, build, configuration, library versions)
_FFMPEG_BANNER = ("ffmpeg version", "built with", "configuration:", "lib", "copyright")


def video_error_reason(exc: BaseException) -> str:
    """Why a video could not be decoded, in whole sentences: imageio's own explanation, then
    ffmpeg's last error line, without ffmpeg's banner (version, build flags, library versions)."""
    import re

    text = str(exc)
    head, _, tail = text.partition("=== stderr ===")
    reason = _sentences(head.strip().rstrip(":"))
    errors = []
    for line in tail.splitlines():
        line = re.sub(r"^\[[^\]]*@ 0x[0-9a-f]+\]\s*", "", line.strip())
        if line and not line.lower().startswith(_FFMPEG_BANNER):
            errors.append(line)
    last = next((ln for ln in reversed(errors) if re.search(r"error|invalid|not found|no such|unsupported", ln, re.I)),
                errors[-1] if errors else "")
    if last and last.lower() not in reason.lower():
        said = f"ffmpeg: {_sentences(last, 200)}"
        reason = f"{reason.rstrip('.')}; {said}" if reason else said
    return reason or type(exc).__name__


def iter_video(path: Path) -> Iterator[np.ndarray]:
    """Decoded frames (H,W,3) uint8 RGB of a video; InputError when it cannot be opened or decoded."""
    import imageio.v3 as iio

    try:
        for frame in iio.imiter(path):
            f = np.asarray(frame)
            yield np.repeat(f[..., None], 3, -1) if f.ndim == 2 else np.ascontiguousarray(f[..., :3])
    except (OSError, ValueError, RuntimeError, IndexError) as exc:
        try:
            import imageio_ffmpeg  # noqa: F401
            hint = ""
        except ImportError:
            hint = " (video decoding needs the imageio-ffmpeg package: pip install imageio-ffmpeg)"
        raise InputError(f"cannot decode video {path}: {video_error_reason(exc)}{hint}") from None


def video_length(path: Path) -> Optional[int]:
    """Number of frames from the container metadata, or None when unknown."""
    import imageio.v3 as iio

    try:
        n = iio.improps(path).shape[0]
    except Exception:  # any plugin failure: the length is only for the progress bar
        return None
    return int(n) if n is not None and math.isfinite(n) and n > 0 else None


class MaskFolder:
    """Mask images of a folder matched to frames by file stem (``<frame name>.<any image ext>``)."""

    def __init__(self, folder: Path):
        self.folder = folder
        self.by_stem: Dict[str, Path] = {}
        for p in _images_in(folder, None):
            self.by_stem.setdefault(p.stem, p)

    def find(self, frame: Frame) -> Path:
        stem = frame.path.stem if frame.path is not None else frame.name
        if stem not in self.by_stem:
            raise InputError(f"no mask named {stem}.* in {self.folder}")
        return self.by_stem[stem]


__all__ = ["Frame", "InputSet", "MaskFolder", "read_photo", "read_mask", "iter_video", "IMAGE_EXTS", "VIDEO_EXTS"]
