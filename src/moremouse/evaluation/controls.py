"""Input controls: the inputs a learned method is also scored with, to show whether it reads its image.

* ``blank``: an image of the background colour (white) of the real input's size, with the real
  input's mask and camera: everything but the pixels.
* ``shuffled``: the same view index of a far-away held-out scene, ``j = (i + n // 2) % n``
  (every evaluation scene is seen by the same cameras, so only the pose differs), preprocessed
  exactly like a real input, with scene i's input pose and the shuffled image's own preprocessed
  intrinsics (``A · K``).

A method that scores as well with a control as with the real input does not use the image.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Any, Dict, Mapping

import torch
from torch import Tensor

from ..cameras import Cameras
from ..data.dataset import DenseViewDataset, cameras_from_sample
from ..utils.images import background_color

log = logging.getLogger(__name__)

#: control name -> what replaces the real input
CONTROLS = {"blank": "all-background (white) image, same mask and camera",
            "shuffled": "the same view of held-out scene (i + n//2) mod n, its own preprocessing"}


@dataclass
class ControlInput:
    """One input as :meth:`ReconstructionMethod.predict` takes it."""

    rgb: Tensor  # (H,W,3)
    mask: Tensor  # (H,W,1)
    camera: Cameras  # 1 view: pose and preprocessed intrinsics
    scene: int  # the scene the pixels come from


def uses_image(method: Any) -> bool:
    """Whether a method reads its input image (plug-ins without the attribute are assumed to)."""
    return bool(getattr(method, "uses_image", True))


def shuffled_index(i: int, n: int) -> int:
    """Dataset index of the scene whose input replaces scene ``i``'s: half the evaluated set away."""
    if not 0 <= i < n:
        raise ValueError(f"shuffled_index: index {i} outside the {n} evaluated scenes")
    return (i + n // 2) % n


def blank_input(sample: Mapping[str, Tensor], background: Any = "white") -> ControlInput:
    """The real input's mask and camera with every pixel set to the background colour."""
    colour = torch.tensor(background_color(background), dtype=sample["input_rgb"].dtype)
    rgb = colour.expand_as(sample["input_rgb"]).clone()
    return ControlInput(rgb, sample["input_mask"].clone(), cameras_from_sample(sample, "input", preprocessed=True),
                        int(sample["scene"]))


def shuffled_input(ds: DenseViewDataset, sample: Mapping[str, Tensor], index: int, n: int) -> ControlInput:
    """Scene ``shuffled_index(index, n)``'s view ``sample["input_view"]``, preprocessed like a real
    input, seen from scene ``index``'s input pose with its own preprocessed intrinsics."""
    scene = ds.indices[shuffled_index(index, n)]
    view = int(sample["input_view"])
    other = ds.input_view(scene, view)
    if not (torch.allclose(other["input_R"], sample["input_R"], atol=1e-5)
            and torch.allclose(other["input_t"], sample["input_t"], atol=1e-5)):
        log.warning("shuffled control: view %d of scene %d has another pose than scene %d's; the input pose "
                    "is scene %d's", view, scene, int(sample["scene"]), int(sample["scene"]))
    h, w = other["input_rgb"].shape[:2]
    camera = Cameras(other["input_K_pre"][None], sample["input_R"][None], sample["input_t"][None], w, h)
    return ControlInput(other["input_rgb"], other["input_mask"], camera, scene)


def control_inputs(ds: DenseViewDataset, sample: Mapping[str, Tensor], index: int, n: int) -> Dict[str, ControlInput]:
    """``{"blank": ..., "shuffled": ...}`` for sample ``index`` of the ``n`` evaluated scenes of ``ds``."""
    return {"blank": blank_input(sample, ds.background), "shuffled": shuffled_input(ds, sample, index, n)}


__all__ = ["CONTROLS", "ControlInput", "uses_image", "shuffled_index", "blank_input", "shuffled_input",
           "control_inputs"]
