"""Foreground masks for ``moremouse-reconstruct`` (registry kind ``segmenter``).

Protocol of a :class:`Segmenter` (numpy in, numpy out, no torch):

1. ``seg.fit(frames)`` is called once, before any mask is asked for, with an iterable over every
   frame of the input (each (H,W,3) uint8 RGB, in input order) when ``seg.needs_sequence`` is true:
   background models learn the empty scene of a fixed camera from the whole folder or video.
   Segmenters of single images leave ``needs_sequence`` false and are never fitted.
2. ``seg(image)`` with one (H,W,3) uint8 RGB frame returns its mask, (H,W) float32 in [0,1]
   (foreground = the animal). A frame in which nothing is found may return an empty mask (the
   runner records the frame as failed) or raise :class:`moremouse.errors.InputError`.
3. A frame's mask depends on that frame only (and, for ``needs_sequence`` segmenters, on what
   ``fit`` saw): a segmenter that draws random numbers seeds its generator on every call, and
   carries no state from one frame to the next (a resumed run gives the masks of an uninterrupted one).

Built-ins need no downloaded weights: ``median_background`` and ``mog2`` (background models of a
fixed-camera video or folder) and ``grabcut`` (one image: OpenCV GrabCut seeded by a box or by the
dark-animal-on-a-light-floor colour prior). The weighted ``sam`` and ``rembg`` keys live in
:mod:`moremouse.reconstruct.segmenters_weighted`.
"""

from __future__ import annotations

import abc

from typing import Iterable, List, Optional, Sequence

import numpy as np

from ..errors import ConfigError, InputError
from ..registry import register


class Segmenter(abc.ABC):
    """Base class: see the module docstring for the ``fit`` / ``__call__`` protocol."""

    #: True: ``fit(frames)`` must see the whole input first (background models)
    needs_sequence = False
    #: fewest frames ``fit`` accepts
    min_fit_frames = 1

    def fit(self, frames: Iterable[np.ndarray]) -> "Segmenter":
        return self

    @abc.abstractmethod
    def __call__(self, image: np.ndarray) -> np.ndarray:
        """(H,W,3) uint8 RGB -> (H,W) float32 mask in [0,1]."""


# -- mask clean-up ---------------------------------------------------------------------------------
def fill_holes(mask: np.ndarray) -> np.ndarray:
    """(H,W) bool with the holes of every component filled."""
    from scipy.ndimage import binary_fill_holes

    return binary_fill_holes(mask)


def components(mask: np.ndarray):
    """(labels (H,W) int32, areas (n,) of labels 1..n) of the 8-connected components of ``mask``."""
    import cv2

    n, labels, stats, _ = cv2.connectedComponentsWithStats(mask.astype(np.uint8), connectivity=8)
    return labels, stats[1:, cv2.CC_STAT_AREA]


def largest_component(mask: np.ndarray, seeds: Optional[np.ndarray] = None) -> np.ndarray:
    """(H,W) bool: the largest component of ``mask`` (with ``seeds``: of those touching a seed)."""
    labels, areas = components(mask)
    if len(areas) == 0:
        return np.zeros_like(mask, bool)
    if seeds is not None and seeds.any():
        touched = np.unique(labels[seeds & mask])
        touched = touched[touched > 0]
        if len(touched):
            return np.isin(labels, touched)
    return labels == (1 + int(np.argmax(areas)))


def clean_mask(mask: np.ndarray, open_px: int = 2, seeds: Optional[np.ndarray] = None) -> np.ndarray:
    """Morphological closing then opening by ``open_px`` (joins cracks, removes specks), the largest
    (or seed-touching) component, holes filled -> (H,W) float32 in {0, 1}."""
    import cv2

    m = mask.astype(np.uint8)
    if open_px > 0:
        k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * open_px + 1, 2 * open_px + 1))
        m = cv2.morphologyEx(cv2.morphologyEx(m, cv2.MORPH_CLOSE, k), cv2.MORPH_OPEN, k)
    return fill_holes(largest_component(m > 0, seeds)).astype(np.float32)


def _check_frame(image: np.ndarray, shape: Optional[Sequence[int]] = None) -> np.ndarray:
    if image.ndim != 3 or image.shape[-1] != 3 or image.dtype != np.uint8:
        raise InputError(f"segmenters take (H,W,3) uint8 RGB frames, got {image.shape} {image.dtype}")
    if shape is not None and tuple(image.shape[:2]) != tuple(shape):
        raise InputError(f"frame is {image.shape[1]}x{image.shape[0]} but the background model was fitted on "
                         f"{shape[1]}x{shape[0]} frames (one fixed camera)")
    return image


class _Subsample:
    """Keeps at most ``cap`` frames evenly spread over a stream of unknown length (the stride
    doubles whenever the store is full)."""

    def __init__(self, cap: int):
        self.cap, self.stride, self.seen, self.kept = max(2, int(cap)), 1, 0, []

    def add(self, frame: np.ndarray) -> None:
        if self.seen % self.stride == 0:
            self.kept.append(frame)
            if len(self.kept) > self.cap:
                self.kept, self.stride = self.kept[::2], self.stride * 2
        self.seen += 1


class _BackgroundModel(Segmenter):
    needs_sequence = True
    min_fit_frames = 3

    def _collect(self, frames: Iterable[np.ndarray], cap: int) -> List[np.ndarray]:
        sub, shape = _Subsample(cap), None
        for f in frames:
            shape = shape or f.shape[:2]
            sub.add(_check_frame(f, shape))
        if len(sub.kept) < self.min_fit_frames:
            raise ConfigError(f"segmenter {self.key!r} is a background model of a fixed camera: it needs a video or a "
                              f"folder of at least {self.min_fit_frames} frames, got {len(sub.kept)}")
        self.shape = shape
        return sub.kept


@register("segmenter", "median_background")
class MedianBackground(_BackgroundModel):
    """Per-pixel median of (up to ``max_fit_frames`` evenly spread) frames is the empty scene; a
    pixel is foreground when a channel differs from it by more than ``threshold`` (0-255 levels).
    Fails where the animal stays in one place for more than half of the frames."""

    key = "median_background"

    def __init__(self, threshold: float = 30.0, max_fit_frames: int = 64, open_px: int = 2):
        self.threshold, self.max_fit_frames, self.open_px = float(threshold), int(max_fit_frames), int(open_px)
        self.background: Optional[np.ndarray] = None

    def fit(self, frames: Iterable[np.ndarray]) -> "MedianBackground":
        self.background = np.median(np.stack(self._collect(frames, self.max_fit_frames)), 0).astype(np.float32)
        return self

    def __call__(self, image: np.ndarray) -> np.ndarray:
        if self.background is None:
            raise RuntimeError("median_background: call fit(frames) first")
        img = _check_frame(image, self.shape).astype(np.float32)
        return clean_mask(np.abs(img - self.background).max(-1) > self.threshold, self.open_px)


@register("segmenter", "mog2")
class MOG2Background(_BackgroundModel):
    """OpenCV's Gaussian-mixture background subtractor (MOG2), learnt over the frames in input order
    (up to ``max_fit_frames``, two passes), then applied to each frame without further learning. The
    mixture components that carry ``background_ratio`` of a pixel's weight are its background: the
    animal may cover a pixel in up to about 1 - ``background_ratio`` of the frames."""

    key = "mog2"

    def __init__(self, var_threshold: float = 16.0, background_ratio: float = 0.7, max_fit_frames: int = 200,
                 open_px: int = 2):
        self.var_threshold, self.background_ratio = float(var_threshold), float(background_ratio)
        self.max_fit_frames, self.open_px = int(max_fit_frames), int(open_px)
        self.model = None

    def fit(self, frames: Iterable[np.ndarray]) -> "MOG2Background":
        import cv2

        kept = self._collect(frames, self.max_fit_frames)
        self.model = cv2.createBackgroundSubtractorMOG2(history=len(kept), varThreshold=self.var_threshold,
                                                        detectShadows=False)
        self.model.setBackgroundRatio(self.background_ratio)
        for _ in range(2):  # two passes: the mixture settles on the background that most frames show
            for f in kept:
                self.model.apply(f[..., ::-1].copy(), learningRate=-1)
        return self

    def __call__(self, image: np.ndarray) -> np.ndarray:
        if self.model is None:
            raise RuntimeError("mog2: call fit(frames) first")
        fg = self.model.apply(_check_frame(image, self.shape)[..., ::-1].copy(), learningRate=0)
        return clean_mask(fg > 127, self.open_px)


# -- GrabCut -------------------------------------------------------------------------------------
def animal_pixels(image: np.ndarray, prior: str = "dark") -> np.ndarray:
    """(H,W) bool: the pixels on the animal's side of Otsu's luminance threshold."""
    import cv2

    if prior not in ("dark", "light"):
        raise ConfigError(f"grabcut prior must be 'dark' or 'light', got {prior!r}")
    _, thr = cv2.threshold(cv2.cvtColor(image, cv2.COLOR_RGB2GRAY), 0, 255, cv2.THRESH_BINARY + cv2.THRESH_OTSU)
    return thr == 0 if prior == "dark" else thr > 0


def colour_prior_seeds(image: np.ndarray, prior: str = "dark") -> np.ndarray:
    """(H,W) bool sure-foreground seeds of an animal darker (``dark``) or lighter (``light``) than the
    floor. The floor is the largest floor-coloured region after an erosion by 2 % of the image side
    (which cuts it from thin bright margins and reflections); seeds are the animal-coloured pixels
    with floor to their left, to their right and below them (the animal stands *on* the floor; a
    dark wall behind it has no floor beside it), opened and reduced to their largest component.
    Failing that, the largest animal-coloured component that does not touch the image border."""
    import cv2

    animal = animal_pixels(image, prior)
    r = max(1, int(0.02 * min(animal.shape)))
    disk = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))
    floor = largest_component(cv2.erode((~animal).astype(np.uint8), disk) > 0)
    left, right = np.maximum.accumulate(floor, 1), np.maximum.accumulate(floor[:, ::-1], 1)[:, ::-1]
    below = np.maximum.accumulate(floor[::-1], 0)[::-1]
    seeds = cv2.morphologyEx((animal & left & right & below).astype(np.uint8), cv2.MORPH_OPEN,
                             np.ones((5, 5), np.uint8)) > 0
    if not seeds.any():
        labels, areas = components(animal)
        border = set(np.unique(np.r_[labels[0], labels[-1], labels[:, 0], labels[:, -1]]).tolist())
        inner = [i + 1 for i in range(len(areas)) if i + 1 not in border]
        if inner:
            seeds = labels == max(inner, key=lambda i: areas[i - 1])
    return largest_component(seeds) if seeds.any() else seeds


def _grow_box(seeds: np.ndarray, expand: float, up: float) -> tuple:
    """(x0, y0, x1, y1) of the seeds' bounding box grown by ``expand`` of its size sideways and
    downwards and by ``up`` of its height upwards (a rearing animal rises above its floor contact)."""
    ys, xs = np.nonzero(seeds)
    h, w = seeds.shape
    x0, x1, y0, y1 = xs.min(), xs.max() + 1, ys.min(), ys.max() + 1
    dx, dy = expand * (x1 - x0), expand * (y1 - y0)
    return (max(0, int(x0 - dx)), max(0, int(y0 - up * (y1 - y0))), min(w, int(x1 + dx + 1)), min(h, int(y1 + dy + 1)))


@register("segmenter", "grabcut")
class GrabCutSegmenter(Segmenter):
    """OpenCV GrabCut on one image.

    Seeded by ``box`` = [x0, y0, x1, y1] (pixels of the input image) when given: the box is probable
    foreground, outside it background (GrabCut's rectangle mode). Otherwise by
    :func:`colour_prior_seeds` (``prior``: ``dark`` animal on a light floor, the C57BL/6 default, or
    ``light``): the seeds are sure foreground (colour model of the fur), the rest of their box grown
    by ``expand`` (and ``up`` upwards) probable background, everything outside it background; with
    ``dark_probable`` the animal-coloured pixels of the box start as probable foreground instead.
    Images whose longer side exceeds ``max_side`` are segmented at that size and the mask resized back.

    Deterministic per frame: GrabCut's colour models start from k-means on OpenCV's global random
    generator, so without a reset a frame's mask would depend on the frames segmented before it (a
    resumed folder differed from an uninterrupted run). Every call seeds that generator with ``seed``
    (``cv2.setRNGSeed``) first: one image gives one mask, whatever came before.
    """

    def __init__(self, box: Optional[Sequence[float]] = None, prior: str = "dark", iterations: int = 5,
                 expand: float = 0.35, up: float = 1.0, dark_probable: bool = False, max_side: int = 512,
                 open_px: int = 1, seed: int = 0):
        if box is not None and len(box) != 4:
            raise ConfigError(f"grabcut box must be [x0, y0, x1, y1] in pixels, got {list(box)}")
        if prior not in ("dark", "light"):
            raise ConfigError(f"grabcut prior must be 'dark' or 'light', got {prior!r}")
        self.box = None if box is None else [float(v) for v in box]
        self.prior, self.iterations, self.expand, self.up = prior, int(iterations), float(expand), float(up)
        self.dark_probable, self.max_side, self.open_px = bool(dark_probable), int(max_side), int(open_px)
        if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed < 2 ** 31:
            raise ConfigError(f"grabcut seed must be an integer in [0, 2^31), got {seed!r}")
        self.seed = seed

    def __call__(self, image: np.ndarray) -> np.ndarray:
        import cv2

        img = _check_frame(image)
        h, w = img.shape[:2]
        scale = min(1.0, self.max_side / max(h, w))
        small = img if scale == 1.0 else cv2.resize(img, (max(1, round(w * scale)), max(1, round(h * scale))),
                                                    interpolation=cv2.INTER_AREA)
        fg = self._segment(small, scale)
        if scale != 1.0:
            fg = cv2.resize(fg.astype(np.float32), (w, h), interpolation=cv2.INTER_LINEAR) > 0.5
        return fill_holes(largest_component(fg)).astype(np.float32)

    def _initial_labels(self, img: np.ndarray, scale: float):
        """(GrabCut label image (h,w) uint8, seeds (h,w) bool or None)."""
        import cv2

        gc = np.full(img.shape[:2], cv2.GC_BGD, np.uint8)
        if self.box is not None:
            x0, y0, x1, y1 = (int(round(v * scale)) for v in self.box)
            x0, y0, x1, y1 = max(0, x0), max(0, y0), min(img.shape[1], x1), min(img.shape[0], y1)
            if x1 - x0 < 2 or y1 - y0 < 2:
                raise InputError(f"grabcut box {self.box} does not cover the {img.shape[1]}x{img.shape[0]} image")
            gc[y0:y1, x0:x1] = cv2.GC_PR_FGD
            return gc, None
        seeds = colour_prior_seeds(img, self.prior)
        if not seeds.any():
            raise InputError(f"grabcut found no {self.prior} animal on a contrasting floor: give "
                             "segmenter.options.box=[x0,y0,x1,y1] or a mask")
        x0, y0, x1, y1 = _grow_box(seeds, self.expand, self.up)
        gc[y0:y1, x0:x1] = cv2.GC_PR_BGD
        if self.dark_probable:
            box = np.zeros_like(seeds)
            box[y0:y1, x0:x1] = True
            gc[box & animal_pixels(img, self.prior)] = cv2.GC_PR_FGD
        gc[seeds] = cv2.GC_FGD
        return gc, seeds

    def _segment(self, img: np.ndarray, scale: float) -> np.ndarray:
        """(h,w) bool foreground of the (resized) image."""
        import cv2

        gc, seeds = self._initial_labels(img, scale)
        bgd, fgd = np.zeros((1, 65), np.float64), np.zeros((1, 65), np.float64)
        cv2.setRNGSeed(self.seed)  # GrabCut's k-means initialisation draws from OpenCV's global generator
        cv2.grabCut(img[..., ::-1].copy(), gc, None, bgd, fgd, self.iterations, cv2.GC_INIT_WITH_MASK)
        fg = (gc == cv2.GC_FGD) | (gc == cv2.GC_PR_FGD)
        if self.open_px > 0:
            k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * self.open_px + 1,) * 2)
            fg = cv2.morphologyEx(fg.astype(np.uint8), cv2.MORPH_OPEN, k) > 0
        return largest_component(fg, seeds)


__all__ = ["Segmenter", "MedianBackground", "MOG2Background", "GrabCutSegmenter", "colour_prior_seeds",
           "animal_pixels", "clean_mask", "largest_component", "fill_holes"]
