"""Captures for avatar training: the synthetic capture generated on first use, frame / camera splits,
and the Lightning data module of ``moremouse-train experiment=agam``.

``avatar_data`` config node (configs/experiment/agam*.yaml):
    root: a capture folder in the documented layout (docs/capture_format.md); null = the synthetic
        capture ``synthetic`` (``moremouse-capture`` settings), rendered once into
        ``<paths.data_dir>/capture-<settings hash>`` with the run's ``body`` and ``pose_prior``.
    frame_range: [start, stop) of frame numbers to draw from (null: every complete frame).
    num_frames: how many frames, uniformly spaced in that range (null: all of them).
    holdout_frames: fraction of the used frames, taken from the end of the sequence, never trained on.
    holdout_cameras: camera names or indices never trained on.
    views_per_step: training cameras rendered per step (drawn at random from the training cameras).
    val_frames: held-out frames scored at each validation; eval_frames: in the final evaluation (null: all).
    seed: training order.
"""

from __future__ import annotations

import hashlib
import logging
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any, Dict, List, Optional

import lightning as L
import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset

from ..body.base import PoseParams
from ..capture.loader import CaptureSequence
from ..data.datamodule import EpochShuffle, ResumableLoader
from ..errors import ConfigError, InputError
from ..utils.config import plain_dict
from ..utils.output_folders import canonical

log = logging.getLogger(__name__)

POSE_KEYS = tuple(f.name for f in fields(PoseParams))


def synthetic_root(data_dir: str, synthetic: Dict[str, Any], body: Dict[str, Any], pose_prior: Dict[str, Any]) -> Path:
    """``<data_dir>/capture-<hash of the settings, body and pose prior>``."""
    key = canonical({"synthetic": synthetic, "body": body, "pose_prior": pose_prior})
    return Path(data_dir).expanduser() / f"capture-{hashlib.sha1(key.encode()).hexdigest()[:12]}"


def ensure_capture(avatar_data: Dict[str, Any], body: Any, pose_prior: Any, data_dir: str) -> Path:
    """The capture folder of ``avatar_data``: ``root``, or the synthetic capture (rendered or resumed now)."""
    if avatar_data.get("root"):
        root = Path(str(avatar_data["root"])).expanduser()
        if not root.is_dir():
            raise InputError(f"avatar_data.root: capture folder {root} not found")
        return root
    from ..capture.pipeline import run_capture

    syn = dict(plain_dict(avatar_data.get("synthetic")) or {})
    if not syn:
        raise ConfigError("avatar_data.root: set the capture folder (avatar_data.root=DIR); this config has no "
                          "synthetic capture to generate")
    body, prior = plain_dict(body), plain_dict(pose_prior)
    root = synthetic_root(data_dir, syn, body, prior)
    cfg = {**syn, "body": body, "pose_prior": prior}
    cfg.setdefault("renderer", {"name": "mesh", "soft_silhouette": False})
    stats = run_capture(cfg, root)
    if stats.get("rendered"):
        log.info("synthetic capture rendered into %s (%s frames)", root, stats.get("rendered"))
    return root


@dataclass
class CaptureSplit:
    """Frame numbers and camera indices (into the capture's cameras) of training and held-out data."""

    train_frames: List[int]
    holdout_frames: List[int]
    train_cameras: List[int]
    holdout_cameras: List[int]

    def to_dict(self) -> Dict[str, List[int]]:
        return {f.name: list(getattr(self, f.name)) for f in fields(self)}


def split_capture(seq: CaptureSequence, avatar_data: Dict[str, Any]) -> CaptureSplit:
    """Frames (``frame_range``, ``num_frames``, ``holdout_frames``) and cameras (``holdout_cameras``)."""
    ids = list(seq.frame_ids)
    rng = avatar_data.get("frame_range")
    if rng is not None:
        lo, hi = int(rng[0]), int(rng[1])
        ids = [f for f in ids if lo <= f < hi]
    n = avatar_data.get("num_frames")
    if n is not None and int(n) < len(ids):
        ids = [ids[int(i)] for i in np.linspace(0, len(ids) - 1, int(n)).round().astype(int)]
    frac = float(avatar_data.get("holdout_frames", 0.2))
    n_hold = int(round(frac * len(ids)))
    if len(ids) - n_hold < 1:
        raise ConfigError(f"avatar_data: {len(ids)} usable frames leave none to train on (holdout_frames={frac})")
    names = list(seq.cameras.names)
    hold = [seq._camera_indices(names, [c])[0] for c in (avatar_data.get("holdout_cameras") or [])]
    train_cams = [i for i in range(len(names)) if i not in hold]
    if not train_cams:
        raise ConfigError(f"avatar_data.holdout_cameras holds out every camera of {names}")
    return CaptureSplit(ids[:len(ids) - n_hold], ids[len(ids) - n_hold:], train_cams, hold)


def frame_item(seq: CaptureSequence, i: int, background: Optional[List[float]] = None) -> Dict[str, Any]:
    """Frame ``i`` of ``seq``: images (C,H,W,3) (over ``background`` where masked), masks (C,H,W,1),
    frame_id, and the pose Ψ as unbatched tensors (theta (J,3), bone_lengths (NB,), ...)."""
    fr = seq.frame(i)
    if fr["params"] is None:
        raise InputError(f"{seq.root}: frame {fr['frame_id']} has no body-model parameters (params/*.npz with "
                         "theta, bone_lengths, rotation, translation, scale); fit them to the meshes first")
    imgs, masks = fr["images"], fr["masks"]
    if masks is None:
        raise InputError(f"{seq.root}: avatar training needs foreground masks (masks/<cam>/<frame>.png)")
    if background is not None:
        bg = torch.tensor(background, dtype=imgs.dtype)
        imgs = imgs * masks + bg * (1 - masks)
    item = {"frame_id": fr["frame_id"], "images": imgs, "masks": masks}
    item.update({k: getattr(fr["params"], k)[0] for k in POSE_KEYS})
    return item


def batch_pose(batch: Dict[str, Any]) -> PoseParams:
    """PoseParams (B) from a collated batch of :func:`frame_item` dicts."""
    return PoseParams(**{k: batch[k] for k in POSE_KEYS})


class CaptureFrames(Dataset):
    """Frames of a capture (a frame-number list) as :func:`frame_item` dicts."""

    def __init__(self, root: Path, frames: List[int], background: Optional[List[float]] = None) -> None:
        self.seq = CaptureSequence(root, frames=frames)
        self.background = background

    def __len__(self) -> int:
        return len(self.seq)

    def __getitem__(self, i: int) -> Dict[str, Any]:
        return frame_item(self.seq, i, self.background)


class AvatarDataModule(L.LightningDataModule):
    """Train loader: one training frame per step (all cameras; the system picks ``views_per_step``);
    val loader: the first ``val_frames`` held-out frames plus as many training frames (scored in the
    held-out cameras)."""

    def __init__(self, avatar_data: Any, body: Any, pose_prior: Any, data_dir: str,
                 background: Optional[List[float]] = None) -> None:
        super().__init__()
        self.cfg = plain_dict(avatar_data)
        self.body, self.pose_prior, self.data_dir = plain_dict(body), plain_dict(pose_prior), data_dir
        self.background = background
        self.root: Optional[Path] = None
        self.split: Optional[CaptureSplit] = None
        self.cameras = None

    def prepare_data(self) -> None:
        if self.root is None:  # once (the CLI prepares it before Lightning's fit calls this again)
            self.root = ensure_capture(self.cfg, self.body, self.pose_prior, self.data_dir)

    def setup(self, stage: Optional[str] = None) -> None:
        if self.root is None:
            self.prepare_data()
        seq = CaptureSequence(self.root)
        self.cameras = seq.cameras
        self.split = split_capture(seq, self.cfg)

    def val_frames(self) -> List[int]:
        n = int(self.cfg.get("val_frames", 2))
        return self.split.holdout_frames[:n] + self.split.train_frames[::max(1, len(self.split.train_frames) // n)][:n]

    def train_dataloader(self) -> DataLoader:
        ds = CaptureFrames(self.root, self.split.train_frames, self.background)
        return ResumableLoader(ds, batch_size=1, sampler=EpochShuffle(len(ds), int(self.cfg.get("seed", 0))),
                               num_workers=int(self.cfg.get("num_workers", 0)))

    def val_dataloader(self) -> DataLoader:
        return DataLoader(CaptureFrames(self.root, self.val_frames(), self.background), batch_size=1)


__all__ = ["AvatarDataModule", "CaptureFrames", "CaptureSplit", "batch_pose", "ensure_capture", "frame_item",
           "split_capture", "synthetic_root"]
