"""Image helpers shared by previews, captures and validation grids: uint8 conversion, tiling, atomic
PNG, reading images at their full bit depth with one-line errors naming the file, and the one
rule for a background colour setting (:func:`background_color`)."""

from __future__ import annotations

import io
import logging
import os
from pathlib import Path
from typing import Optional, Sequence, Tuple, Union

import numpy as np

from ..errors import ConfigError, InputError
from .files import existing_file
from .paths import atomic_path

log = logging.getLogger(__name__)

ArrayLike = Union[np.ndarray, "torch.Tensor"]  # noqa: F821


def to_uint8(img: ArrayLike, rgb: bool = True) -> np.ndarray:
    """(H,W), (H,W,1) or (H,W,3) float in [0,1] (or uint8) -> (H,W,3) uint8.

    With ``rgb=False`` only the dtype changes (the channel layout is kept).
    """
    if hasattr(img, "detach"):
        img = img.detach().float().cpu().numpy()
    img = np.asarray(img)
    if img.dtype != np.uint8:
        img = (np.clip(img.astype(np.float32), 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)
    if not rgb:
        return img
    if img.ndim == 2:
        img = img[..., None]
    if img.shape[-1] == 1:
        img = np.repeat(img, 3, axis=-1)
    return img[..., :3]


# -- background colours ----------------------------------------------------------------------------
#: the named backgrounds
BACKGROUNDS = {"white": (1.0, 1.0, 1.0), "black": (0.0, 0.0, 0.0)}
BackgroundSpec = Union[str, float, Sequence[float], ArrayLike]


def background_color(spec: BackgroundSpec) -> Tuple[float, float, float]:
    """A background colour setting -> its RGB triple, every value in [0, 1].

    The one rule for every ``background`` option (dense-view sources, renderers of the network,
    model inputs, controls, external renders): a name (``"white"``, ``"black"``), one grey level,
    or three values (list, tuple, array or tensor). Anything else (another name, 2 or 4 values, a
    value outside [0, 1], NaN) is one :class:`~moremouse.errors.ConfigError` line (a ValueError)
    naming the value. Callers that need a tensor make one: ``torch.tensor(background_color(bg))``.
    """
    if isinstance(spec, str):
        if spec not in BACKGROUNDS:
            raise ConfigError(f"background must be {' or '.join(map(repr, BACKGROUNDS))}, a grey level or an RGB "
                              f"triple, got {spec!r}")
        return BACKGROUNDS[spec]
    raw = spec.detach().cpu().tolist() if hasattr(spec, "detach") else spec
    try:
        vals = np.asarray(raw if np.ndim(raw) == 0 else list(raw), dtype=np.float64).reshape(-1).tolist()
    except (TypeError, ValueError):
        vals = []
    if len(vals) == 1:
        vals = vals * 3
    if len(vals) != 3 or not all(0.0 <= v <= 1.0 for v in vals):
        raise ConfigError(f"background colour must be a name, a grey level or 3 values, each in [0, 1], got {spec!r}")
    return (vals[0], vals[1], vals[2])


def tile_grid(rows: Sequence[Sequence[ArrayLike]], pad: int = 2, pad_value: int = 255,
              size: Optional[Tuple[int, int]] = None, resample: str = "nearest") -> np.ndarray:
    """Rows of images -> one (H,W,3) uint8 grid.

    Every tile is resized to ``size`` = (h, w) (default: the first tile's size) with ``resample``
    ("nearest" or "bilinear"); tiles are separated and framed by ``pad`` pixels of ``pad_value``.
    """
    from PIL import Image

    filters = {"nearest": Image.NEAREST, "bilinear": Image.BILINEAR}
    if resample not in filters:
        raise ValueError(f"tile_grid: resample must be one of {sorted(filters)}, got {resample!r}")
    tiles = [[to_uint8(x) for x in row] for row in rows if len(row)]
    if not tiles:
        raise ValueError("tile_grid: no images")
    th, tw = size if size is not None else tiles[0][0].shape[:2]
    ncol = max(len(r) for r in tiles)
    grid = np.full((len(tiles) * (th + pad) + pad, ncol * (tw + pad) + pad, 3), pad_value, np.uint8)
    for i, row in enumerate(tiles):
        for j, t in enumerate(row):
            if t.shape[:2] != (th, tw):
                t = np.asarray(Image.fromarray(t).resize((tw, th), filters[resample]))
            y, x = pad + i * (th + pad), pad + j * (tw + pad)
            grid[y:y + th, x:x + tw] = t
    return grid


def save_png(path: os.PathLike, img: ArrayLike, keep_gray: bool = False, compress_level: int = 6) -> None:
    """Write an image atomically (temp file + rename).

    By default every image is written RGB. With ``keep_gray`` an (H,W) or (H,W,1) image is written
    as an 8-bit gray PNG and an (H,W,3) one as RGB; other shapes are an error. ``compress_level``
    (0-9) trades file size for speed (1 for per-frame captures).
    """
    from PIL import Image

    arr = to_uint8(img, rgb=not keep_gray)
    if arr.size == 0:
        raise InputError(f"save_png {path}: cannot write an empty image (shape {tuple(arr.shape)}); "
                         "an image size setting is 0")
    if keep_gray:
        if arr.ndim == 3 and arr.shape[-1] == 1:
            arr = arr[..., 0]
        if arr.ndim not in (2, 3) or (arr.ndim == 3 and arr.shape[-1] != 3):
            raise ValueError(f"save_png {path}: expected (H,W,3) or (H,W[,1]) image, got {arr.shape}")
    with atomic_path(path, suffix=".png") as tmp:
        Image.fromarray(arr).save(tmp, format="PNG", compress_level=compress_level)


# -- reading -----------------------------------------------------------------------------------
ImageSource = Union[os.PathLike, str, bytes]
#: ITU-R 601 luma weights (what PIL's RGB -> L conversion uses)
LUMA = np.array([0.299, 0.587, 0.114], dtype=np.float32)


def _image_bytes(src: ImageSource, what: str, name: Optional[str]) -> Tuple[bytes, str]:
    if isinstance(src, (bytes, bytearray, memoryview)):
        return bytes(src), name or what
    p = existing_file(src, what)
    return p.read_bytes(), name or str(p)


def _decode_16bit_colour(data: bytes, name: str) -> Optional[np.ndarray]:
    """A 16-bit RGB(A) PNG at full depth (PIL keeps only 8 bits of colour images), via OpenCV when
    it is installed; None without it."""
    try:
        import cv2
    except ImportError:
        log.warning("%s: 16-bit colour image read at 8 bits (install opencv-python-headless for full depth)", name)
        return None
    arr = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    if arr is None or arr.dtype != np.uint16 or arr.ndim != 3:
        return None
    arr = arr[..., [2, 1, 0, 3][: arr.shape[-1]]]  # OpenCV's BGR(A) -> RGB(A)
    return arr.astype(np.float32) / 65535.0


def decoder_error(exc: BaseException) -> str:
    """A short, file-free description of PIL's / numpy's decoding error ``exc``."""
    from PIL import UnidentifiedImageError

    if isinstance(exc, UnidentifiedImageError):
        return "unknown or damaged image format"
    return f"{type(exc).__name__}: {' '.join(str(exc).split())[:120]}"


def image_read_error(what: str, name: str, exc: BaseException) -> InputError:
    """The one-line error of an image that cannot be decoded: ``cannot read <what> <name>: <why>``,
    or, for an image over PIL's decompression-bomb limit, its size and the limit to resize below."""
    from PIL import Image

    if isinstance(exc, Image.DecompressionBombError):
        return InputError(f"{what} {name} is too large to read safely ({' '.join(str(exc).split())}); resize it "
                          f"below {Image.MAX_IMAGE_PIXELS * 2} pixels")
    return InputError(f"cannot read {what} {name}: {decoder_error(exc)}")


def _decode(data: bytes, name: str, what: str, orient: bool) -> Tuple[np.ndarray, str]:
    """Image bytes -> (float32 (H,W,C) in [0,1], C in 1..4, at the file's bit depth; PIL mode)."""
    from PIL import Image, ImageOps, UnidentifiedImageError

    try:
        with Image.open(io.BytesIO(data)) as im:
            mode = im.mode
            turned = orient and im.getexif().get(0x0112, 1) not in (0, 1)  # EXIF orientation tag
            deep = any(str(getattr(t, "args", "")).endswith(";16B") for t in im.tile)
            if mode in ("RGB", "RGBA") and deep and not turned:
                arr = _decode_16bit_colour(data, name)
                if arr is not None:
                    return arr, mode
            if turned:
                im = ImageOps.exif_transpose(im)
            if im.mode.startswith("I;16") or im.mode == "I":
                arr = np.asarray(im).astype(np.float32) / 65535.0
            elif im.mode == "F":
                arr = np.asarray(im, dtype=np.float32)
            else:
                if im.mode not in ("L", "LA", "RGB", "RGBA"):
                    im = im.convert("RGBA" if "transparency" in im.info or "A" in im.mode else "RGB")
                arr = np.asarray(im).astype(np.float32) / 255.0
    except (UnidentifiedImageError, OSError, ValueError, SyntaxError, Image.DecompressionBombError) as exc:
        raise image_read_error(what, name, exc) from exc  # PIL's decoder errors, in one line
    if arr.size == 0:
        raise InputError(f"{name}: empty {what} (shape {arr.shape})")
    return np.clip(arr if arr.ndim == 3 else arr[..., None], 0.0, 1.0), mode


def decode_image(src: ImageSource, what: str = "image", name: Optional[str] = None,
                 orient: bool = False) -> Tuple[np.ndarray, str]:
    """The project's one image decoder: a file (or its bytes) -> (float32 (H,W,C) in [0,1] at the
    file's full bit depth, the file's PIL mode).

    ``C`` is 1 (grey), 2 (grey + alpha), 3 (RGB) or 4 (RGBA): palette images become RGB, or RGBA
    when they have transparency; other modes (CMYK, 1-bit, ...) become RGB. 16-bit PNGs keep all
    16 bits (16-bit colour needs OpenCV, else it is read at 8 bits with a warning). ``orient``:
    apply the EXIF orientation tag, as for a photo (data images, such as renders, textures and
    masks, are read as stored). A missing, undecodable, oversized or empty image is one
    :class:`~moremouse.errors.InputError` line naming it (``what``, and ``name`` or the path).
    """
    data, label = _image_bytes(src, what, name)
    return _decode(data, label, what, orient)


def _channels(arr: np.ndarray, channels: Optional[int]) -> np.ndarray:
    c = arr.shape[-1]
    if channels is None or c == channels:
        return arr
    if channels == 1:
        return arr[..., :1] if c <= 2 else (arr[..., :3] @ LUMA)[..., None]
    if channels == 3:
        return np.repeat(arr[..., :1], 3, axis=-1) if c <= 2 else arr[..., :3]
    raise ValueError(f"channels must be 1, 3 or None, got {channels}")


def read_image(src: ImageSource, what: str = "image", channels: Optional[int] = 3,
               name: Optional[str] = None) -> np.ndarray:
    """An image file (or its bytes) -> float32 (H,W,channels) in [0,1] at its full bit depth.

    16-bit PNGs keep all 16 bits (a 16-bit grey PNG is not clipped to white; 16-bit colour needs
    OpenCV, else it is read at 8 bits with a warning). ``channels``: 3 (RGB; grey is repeated,
    alpha dropped), 1 (grey; colour by luma) or None (as stored). ``what`` / ``name`` name the
    image in errors: a missing, unreadable or empty image is one
    :class:`~moremouse.errors.InputError` line.
    """
    return _channels(decode_image(src, what, name)[0], channels)


def read_image_uint8(src: ImageSource, what: str = "image", channels: Optional[int] = 3,
                     name: Optional[str] = None) -> np.ndarray:
    """:func:`read_image` rounded to uint8 (H,W,channels); 8-bit files keep their exact values."""
    return to_uint8(read_image(src, what, channels, name), rgb=False)

