"""Input-blind reference: the best constant prediction per evaluation camera.

For every requested camera it predicts the pixel-wise mean of the ground-truth renders of
training-split frames seen from that camera (the dataset's body, pose prior, scene source and
renderer, as the dataset generation renders them): the mean RGB is the MSE-optimal constant image,
the mean mask (binarised at 0.5 by IoU: pixels covered in most frames) and the mean embedding come
with it. A method that reads its image should beat it; one that learned only the average mouse
will not.
"""

from __future__ import annotations

from typing import Any, Dict, List, Optional, Tuple

import numpy as np
import torch
from torch import Tensor

from ..errors import ConfigError
from ..cameras import Cameras
from ..registry import register
from ..utils.config import plain_dict
from .base import ReconstructionMethod

FIELDS = ("rgb", "mask", "embedding")


def training_frames(generation: Any) -> List[int]:
    """Pose-sequence frames of the training split of a ``data.generation`` config, in plan order
    (each once, however many view sets it has)."""
    from ..data.plan import plan_scenes

    return list(dict.fromkeys(s.frame for s in plan_scenes(plain_dict(generation))["train"]))


def training_source(who: str, body: Any, pose_prior: Any, generation: Any, num_frames: Optional[int] = None,
                    scene_source: Any = None, device: Optional[str] = None) -> Tuple[List[int], Any]:
    """(frames, scene source) of the references that render the dataset's training poses: at most
    ``num_frames`` training frames (:func:`training_frames`, evenly spread; None = all) and the
    dataset's scene source built from its configs (``scene_source``: one already built; ``device``:
    where it renders, default CUDA when available, as the generator). ``who`` names the method in
    the one-line :class:`ConfigError` for a missing config."""
    from ..data.plan import even_subset

    if generation is None:
        raise ConfigError(f"{who} needs the dataset's generation config (data.generation)")
    gen = plain_dict(generation)
    frames = even_subset(training_frames(gen), None if num_frames is None else int(num_frames))
    if not frames:
        raise ConfigError(f"{who}: the generation config plans no training frames")
    if scene_source is None:
        from ..data.generate import build_source

        if body is None or pose_prior is None:
            raise ConfigError(f"{who} needs the dataset's body and pose_prior configs (or a scene_source)")
        scene_source = build_source(gen, plain_dict(body), plain_dict(pose_prior), device)
    return frames, scene_source


def camera_key(cameras: Cameras, i: int) -> bytes:
    """Bytes identifying camera ``i`` of ``cameras``: K, R, t, distortion and the image size."""
    parts = [np.ascontiguousarray(x[i].detach().cpu().numpy(), dtype=np.float32).tobytes()
             for x in (cameras.K, cameras.R, cameras.t, cameras.dist)]
    return b"".join(parts) + np.asarray([cameras.width, cameras.height], dtype=np.int64).tobytes()


@register("baseline", "mean_target")
class MeanTargetBaseline(ReconstructionMethod):
    """Mean ground truth of ``num_frames`` training frames per camera (no image input used).

    Args:
        body, pose_prior: the dataset's body-model and pose-prior configs.
        generation: the dataset's ``data.generation`` config (scene source, renderer, frames).
        num_frames: training frames averaged, evenly spread over the split; None = all of them.
        scene_source: an already built scene source (``render_scene(frame, cameras)``) instead
            of building the dataset's from the configs.
        device: where the scene source renders (default: CUDA when available, as the generator).
    Each camera (keyed on K, R, t, distortion, width, height) is rendered once per frame, on its
    first request; later requests reuse the cached means.
    """

    label = "mean target (train frames)"
    uses_image = False

    def __init__(self, body: Any = None, pose_prior: Any = None, generation: Any = None, num_frames: Optional[int] = 64,
                 scene_source: Any = None, device: Optional[str] = None) -> None:
        self.frames, self.source = training_source("mean_target", body, pose_prior, generation, num_frames,
                                                   scene_source, device)
        self._cache: Dict[bytes, Dict[str, Tensor]] = {}

    def _render_means(self, cameras: Cameras) -> List[Dict[str, Tensor]]:
        """Per camera ``{rgb, mask, embedding}`` (H,W,C): the mean over ``self.frames``."""
        sums: Dict[str, Tensor] = {}
        for f in self.frames:
            out = self.source.render_scene(int(f), cameras)
            for k in FIELDS:
                v = out[k].detach().to("cpu", torch.float64)
                sums[k] = v if k not in sums else sums[k] + v
        means = {k: (v / len(self.frames)).float() for k, v in sums.items()}
        return [{k: v[i] for k, v in means.items()} for i in range(len(cameras))]

    @torch.no_grad()
    def predict(self, input_rgb: Tensor, input_mask: Tensor, cameras: Cameras,
                input_camera: Optional[Cameras] = None) -> Dict[str, Tensor]:
        keys = [camera_key(cameras, i) for i in range(len(cameras))]
        missing = list(dict.fromkeys(k for k in keys if k not in self._cache))
        if missing:
            first = [keys.index(k) for k in missing]
            for k, mean in zip(missing, self._render_means(cameras[first])):
                self._cache[k] = mean
        return {f: torch.stack([self._cache[k][f] for k in keys]) for f in FIELDS}


__all__ = ["MeanTargetBaseline", "training_frames", "training_source", "camera_key"]
