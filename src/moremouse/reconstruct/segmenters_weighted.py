"""Segmenters that need downloaded weights (registry kind ``segmenter``): ``sam`` and ``rembg``.

Their code calls the real library when it and its weights are present; otherwise building them
fails with one line saying what to install and where the weights go (nothing is downloaded: the
libraries' own automatic downloads are never triggered). Not verified on this machine, which has
neither library nor weights.
"""

from __future__ import annotations

import importlib
import os
from pathlib import Path
from typing import Optional

import numpy as np

from ..errors import ConfigError, InputError
from ..registry import register
from .segmenters import Segmenter, _check_frame, colour_prior_seeds, fill_holes, largest_component

#: environment variable naming a SAM checkpoint file (``sam_vit_b_01ec64.pth`` and the like)
SAM_ENV = "MOREMOUSE_SAM_CHECKPOINT"


def _import(module: str, pip_name: str, key: str):
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        raise ConfigError(f"segmenter {key!r} needs the {pip_name!r} package ({exc.name or module} is not "
                          f"installed): pip install {pip_name}") from None


@register("segmenter", "sam")
class SAMSegmenter(Segmenter):
    """Segment Anything (``segment_anything``), prompted with a box: ``box`` = [x0, y0, x1, y1] when
    given, else the box of the dark-animal colour prior (:func:`colour_prior_seeds`), else the whole
    image; the highest-scoring of SAM's three masks is kept.

    Args:
        checkpoint: the SAM checkpoint file (default ``$MOREMOUSE_SAM_CHECKPOINT``).
        model_type: ``vit_b`` | ``vit_l`` | ``vit_h`` (must match the checkpoint).
        device: torch device of the SAM model.
    """

    def __init__(self, checkpoint: Optional[str] = None, model_type: str = "vit_b", box=None,
                 prior: str = "dark", device: str = "cpu"):
        ckpt = checkpoint or os.environ.get(SAM_ENV)
        sam = _import("segment_anything", "segment-anything", "sam")
        if not ckpt or not Path(ckpt).is_file():
            raise ConfigError(f"segmenter 'sam' needs a SAM checkpoint file ({model_type}, e.g. sam_vit_b_01ec64.pth "
                              f"from the segment-anything release): pass segmenter.checkpoint=PATH or set ${SAM_ENV}"
                              + (f"; {ckpt} does not exist" if ckpt else ""))
        if model_type not in sam.sam_model_registry:
            raise ConfigError(f"sam model_type must be one of {sorted(sam.sam_model_registry)}, got {model_type!r}")
        model = sam.sam_model_registry[model_type](checkpoint=str(ckpt)).to(device)
        self.predictor = sam.SamPredictor(model)
        self.box, self.prior = box, prior

    def _prompt(self, image: np.ndarray) -> np.ndarray:
        if self.box is not None:
            return np.asarray(self.box, np.float32)
        seeds = colour_prior_seeds(image, self.prior)
        h, w = image.shape[:2]
        if not seeds.any():
            return np.array([0, 0, w, h], np.float32)
        ys, xs = np.nonzero(seeds)
        pad = 0.35 * max(np.ptp(xs), np.ptp(ys))
        return np.array([max(0, xs.min() - pad), max(0, ys.min() - pad), min(w, xs.max() + pad),
                         min(h, ys.max() + pad)], np.float32)

    def __call__(self, image: np.ndarray) -> np.ndarray:
        img = _check_frame(image)
        self.predictor.set_image(img)
        masks, scores, _ = self.predictor.predict(box=self._prompt(img), multimask_output=True)
        return fill_holes(largest_component(masks[int(np.argmax(scores))] > 0)).astype(np.float32)


#: rembg model names and their weight files (what ``rembg.new_session`` would download)
REMBG_FILES = {"u2net": "u2net.onnx", "u2netp": "u2netp.onnx", "isnet-general-use": "isnet-general-use.onnx",
               "silueta": "silueta.onnx", "birefnet-general": "BiRefNet-general-epoch_244.onnx"}


def rembg_home() -> Path:
    """Where rembg looks for its weights: ``$U2NET_HOME``, else ``~/.u2net``."""
    return Path(os.environ.get("U2NET_HOME") or Path.home() / ".u2net").expanduser()


@register("segmenter", "rembg")
class RembgSegmenter(Segmenter):
    """``rembg`` background removal (ONNX models, run by onnxruntime) with ``model`` one of
    :data:`REMBG_FILES`; its weight file must already be in :func:`rembg_home`."""

    def __init__(self, model: str = "u2net", threshold: float = 0.5):
        if model not in REMBG_FILES:
            raise ConfigError(f"rembg model must be one of {sorted(REMBG_FILES)}, got {model!r}")
        rembg = _import("rembg", "rembg", "rembg")
        weights = rembg_home() / REMBG_FILES[model]
        if not weights.is_file():
            raise ConfigError(f"segmenter 'rembg' needs the {model} weights at {weights} (set $U2NET_HOME to the "
                              f"folder holding {REMBG_FILES[model]}); they are not downloaded here")
        self.session, self.remove, self.threshold = rembg.new_session(model), rembg.remove, float(threshold)

    def __call__(self, image: np.ndarray) -> np.ndarray:
        out = np.asarray(self.remove(_check_frame(image), session=self.session, only_mask=True))
        if out.ndim == 3:
            out = out[..., -1]
        if out.shape != image.shape[:2]:
            raise InputError(f"rembg returned a {out.shape} mask for a {image.shape[:2]} image")
        return fill_holes(largest_component(out / 255.0 > self.threshold)).astype(np.float32)


__all__ = ["SAMSegmenter", "RembgSegmenter", "SAM_ENV", "REMBG_FILES", "rembg_home"]
