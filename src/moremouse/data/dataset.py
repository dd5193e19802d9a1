"""The dense-view training dataset: one sample = one scene, an input view and target views.

As in the paper, two random distinct views of a scene are the input / target pair
(``num_target_views`` > 1 adds more targets). The input image goes through
:func:`preprocess_input` (mask centroid to the centre, scale normalised) exactly as at
inference; targets keep their original cameras since the mouse sits at the world origin.
"""

from __future__ import annotations

from pathlib import Path
from typing import Dict, List, Optional, Sequence

import numpy as np
import torch
from torch import Tensor
from torch.utils.data import Dataset, default_collate

from ..errors import ConfigError, InputError
from ..cameras import Cameras
from ..registry import register
from ..utils.images import background_color
from .codec import FIELDS
from .preprocess import preprocess_input, transform_intrinsics
from .shards import ShardReader, read_manifest

TARGET_FIELDS = ("rgb", "mask", "depth", "embedding", "normal")


@register("dataset", "dense_view")
class DenseViewDataset(Dataset):
    """Map-style dataset over the scenes of one split.

    Args:
        root: dataset folder (holds manifest.json and <split>/shard-*.tar).
        split: ``"train"`` or ``"eval"``.
        num_target_views: target views per sample, all distinct from the input view; None =
            every view but the input (the held-out scenes' protocol).
        input_fraction: bounding-box extent / image side after input preprocessing.
        input_size: (H, W) of the preprocessed input; default the rendered size.
        deterministic: pick views from ``seed + index`` (validation) instead of fresh randomness.
        scenes: optional subset of scene indices.
    Sample (tensors, float32):
        input_rgb (H,W,3), input_mask (H,W,1), input_transform (3,3) = A,
        input_K (3,3) original, input_K_pre (3,3) = A·K, input_R (3,3), input_t (3,),
        target_rgb (V,H,W,3), target_mask (V,H,W,1), target_depth (V,H,W,1),
        target_embedding (V,H,W,3), target_normal (V,H,W,3), target_K (V,3,3), target_R, target_t,
        input_view, target_views (long), frame, scene (long), image_size (2,) = (H, W).
    """

    def __init__(self, root: str, split: str = "train", num_target_views: Optional[int] = 1, input_fraction: float = 0.75,
                 input_size: Optional[Sequence[int]] = None, deterministic: bool = False, seed: int = 0,
                 scenes: Optional[Sequence[int]] = None, target_fields: Sequence[str] = TARGET_FIELDS) -> None:
        self.root = Path(root)
        manifest = read_manifest(self.root)
        if split not in manifest["splits"]:
            raise InputError(f"{self.root}: split {split!r} not in the manifest ({', '.join(manifest['splits'])})")
        info = manifest["splits"][split]
        self.reader = ShardReader(self.root / split, [s["index"] for s in info["shards"]])
        self.split, self.num_views = split, int(info["num_views"])
        self.background = manifest["generation"].get("source", {}).get("background", "white")
        if num_target_views is None:
            num_target_views = self.num_views - 1
        if not 1 <= num_target_views <= self.num_views - 1:
            raise ConfigError(f"num_target_views must be in [1, {self.num_views - 1}] for {self.num_views}-view scenes, "
                              f"got {num_target_views}")
        bad = [f for f in target_fields if f not in FIELDS]
        if bad:
            raise ConfigError(f"unknown target fields {bad}; known: {', '.join(FIELDS)}")
        self.num_target_views, self.input_fraction = int(num_target_views), float(input_fraction)
        self.input_size = tuple(input_size) if input_size else None
        self.deterministic, self.seed = deterministic, int(seed)
        self.indices = list(range(len(self.reader))) if scenes is None else [int(i) for i in scenes]
        self.target_fields = tuple(target_fields)

    def __len__(self) -> int:
        return len(self.indices)

    def choose_views(self, index: int) -> List[int]:
        """[input, *targets]: 1 + num_target_views distinct view indices."""
        g = torch.Generator().manual_seed(self.seed + index) if self.deterministic else None
        return torch.randperm(self.num_views, generator=g)[: 1 + self.num_target_views].tolist()

    def __getitem__(self, index: int) -> Dict[str, Tensor]:
        scene = self.indices[index]
        meta = self.reader.meta(scene)
        cams = Cameras.from_dict(meta["cameras"])
        views = self.choose_views(index)
        inp, tgt = views[0], views[1:]
        fields = sorted(set(self.target_fields) | {"rgb", "mask"})
        arr = self.reader.views(scene, views, fields)
        t = {k: torch.from_numpy(np.ascontiguousarray(v)) for k, v in arr.items()}
        out = {**self._input_fields(t["rgb"][0], t["mask"][0], cams, inp),
               "target_K": cams.K[tgt], "target_R": cams.R[tgt], "target_t": cams.t[tgt],
               "input_view": torch.tensor(inp), "target_views": torch.tensor(tgt),
               "frame": torch.tensor(int(meta["frame"])), "scene": torch.tensor(scene),
               "image_size": torch.tensor([cams.height, cams.width])}
        for f in self.target_fields:
            out[f"target_{f}"] = t[f][1:]
        return out

    def input_view(self, scene: int, view: int) -> Dict[str, Tensor]:
        """View ``view`` of scene ``scene`` (a reader index, see ``indices``) as a sample's input:
        ``input_rgb, input_mask, input_transform, input_K, input_K_pre, input_R, input_t``,
        preprocessed exactly as in :meth:`__getitem__`."""
        cams = Cameras.from_dict(self.reader.meta(scene)["cameras"])
        arr = self.reader.views(scene, [int(view)], ["rgb", "mask"])
        rgb, mask = (torch.from_numpy(np.ascontiguousarray(arr[k][0])) for k in ("rgb", "mask"))
        return self._input_fields(rgb, mask, cams, int(view))

    def _input_fields(self, rgb: Tensor, mask: Tensor, cams: Cameras, view: int) -> Dict[str, Tensor]:
        img, m, A = preprocess_input(rgb, mask, fraction=self.input_fraction, out_size=self.input_size,
                                     background=torch.tensor(background_color(self.background)))
        return {"input_rgb": img, "input_mask": m, "input_transform": A, "input_K": cams.K[view],
                "input_K_pre": transform_intrinsics(cams.K[view], A), "input_R": cams.R[view], "input_t": cams.t[view]}


def collate_scenes(samples: List[Dict[str, Tensor]]) -> Dict[str, Tensor]:
    """Stack samples into a batch (a leading B on every tensor)."""
    return default_collate(samples)


def cameras_from_sample(sample: Dict[str, Tensor], which: str = "target", batch_index: Optional[int] = None,
                        preprocessed: bool = False) -> Cameras:
    """Rebuild :class:`Cameras` from a sample (or one element of a batch).

    ``which="target"`` gives the V target cameras, ``"input"`` the input camera (with
    ``preprocessed`` its intrinsics after the input transform, A·K).
    """
    def pick(name: str) -> Tensor:
        x = sample[name]
        return x[batch_index] if batch_index is not None else x

    size = pick("image_size")
    h, w = int(size[0]), int(size[1])
    if which == "target":
        return Cameras(pick("target_K"), pick("target_R"), pick("target_t"), w, h)
    if which == "input":
        K = pick("input_K_pre" if preprocessed else "input_K")
        if preprocessed:
            h, w = pick("input_rgb").shape[-3], pick("input_rgb").shape[-2]
        return Cameras(K[None], pick("input_R")[None], pick("input_t")[None], w, h)
    raise ValueError(f"which must be 'target' or 'input', got {which!r}")
