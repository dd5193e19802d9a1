"""The AGAM LightningModule (registry kind ``system``, key ``agam``): trains the avatar on a capture.

Each step takes one training frame, renders ``views_per_step`` of its training cameras (drawn at
random) and applies :class:`~moremouse.avatar.loss.AvatarLoss`. Validation scores the held-out
views of a few frames (:mod:`moremouse.avatar.evaluate`) and writes ``val_images/val_stepN.png``
(rendered | ground truth per held-out view). Checkpoints hold everything needed to rebuild the
avatar (:func:`load_avatar`): its config, the body config and the weights.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any, Dict, Optional

import lightning as L
import torch

from ..registry import register
from ..systems.optim import lightning_optimizers
from ..systems.rng import RngCheckpointMixin
from ..utils.config import plain_dict
from ..utils.images import save_png
from .data import batch_pose
from .evaluate import picture_grid, score_frame, summarise
from .loss import AvatarLoss
from .model import AGAMAvatar, build_avatar

log = logging.getLogger(__name__)


@register("system", "agam")
class AGAMSystem(RngCheckpointMixin, L.LightningModule):
    """AGAM Gaussian-avatar training on a multi-view capture (L1 + SSIM + LPIPS + TV, the paper's objective).

    Args:
        avatar: ``configs/avatar/*.yaml`` node (options of :class:`AGAMAvatar` + ``loss`` weights).
        body: body registry config of the capture.
        optim: ``{lr, weight_decay, betas, warmup_steps, total_steps, min_lr_ratio}``.
        views_per_step: training cameras rendered per step.
        visuals: ``{out_dir}`` for validation pictures (None: none).
        avatar_data: the data settings, recorded with the checkpoint (a resume with other ones is refused).
    """

    def __init__(self, avatar: Any, body: Any, optim: Any, views_per_step: int = 2,
                 visuals: Optional[Any] = None, avatar_data: Optional[Any] = None) -> None:
        super().__init__()
        self.save_hyperparameters({"avatar": plain_dict(avatar), "body": plain_dict(body), "optim": plain_dict(optim),
                                   "views_per_step": int(views_per_step), "visuals": plain_dict(visuals),
                                   "avatar_data": plain_dict(avatar_data)})
        self.avatar = build_avatar(avatar, body)
        self.criterion = AvatarLoss(**(plain_dict(avatar).get("loss") or {}))
        self.optim_cfg = plain_dict(optim)
        self.views_per_step = int(views_per_step)
        self.visuals = plain_dict(visuals) or {}
        self.cameras = None  # the capture's Cameras (set from the data module, or by the caller)
        self.split = None
        self._val_rows: list = []
        self._val_pics: list = []

    def setup(self, stage: str) -> None:
        dm = getattr(self.trainer, "datamodule", None) if self._trainer is not None else None
        if dm is not None and getattr(dm, "cameras", None) is not None:
            self.cameras, self.split = dm.cameras, dm.split

    # -- steps --------------------------------------------------------------------------------
    def training_step(self, batch: Dict[str, Any], batch_idx: int) -> torch.Tensor:
        train_cams = self.split.train_cameras
        pick = torch.randperm(len(train_cams))[:self.views_per_step].tolist()
        ids = [train_cams[i] for i in pick]
        pose = batch_pose(batch)
        gauss = self.avatar(pose)
        pred = self.avatar.splat(gauss, 0, self.cameras[ids])
        target = {"rgb": batch["images"][0][ids], "mask": batch["masks"][0][ids]}
        total, terms = self.criterion(pred, target, gauss)
        self.log("train/loss", total, prog_bar=True, batch_size=1)
        for k, v in terms.items():
            self.log(f"train/{k}", v, batch_size=1)
        return total

    def validation_step(self, batch: Dict[str, Any], batch_idx: int) -> None:
        fid = int(batch["frame_id"][0])
        hold_frame = fid in set(self.split.holdout_frames)
        rows, pics = score_frame(self.avatar, batch_pose(batch), self.cameras, batch["images"][0], batch["masks"][0],
                                 list(range(len(self.cameras))), hold_frame, self.split.holdout_cameras, fid)
        self._val_rows += rows
        self._val_pics += [p for p, r in zip(pics, rows) if r["group"] != "novel_pose"] or pics[:2]

    def on_validation_epoch_end(self) -> None:
        summary = summarise(self._val_rows)
        for g, e in summary.items():
            for k in ("psnr", "ssim", "iou"):
                if e.get(k) is not None:
                    self.log(f"val/{k}_{g}", e[k], batch_size=1)
        out_dir = self.visuals.get("out_dir")
        if out_dir and self._val_pics and not self.trainer.sanity_checking and self.trainer.is_global_zero:
            save_png(Path(out_dir) / f"val_step{self.global_step:07d}.png", picture_grid(self._val_pics))
        self._val_rows, self._val_pics = [], []

    # -- optimisation -------------------------------------------------------------------------
    def configure_optimizers(self):
        return lightning_optimizers(self, self.optim_cfg, lr=3e-3, weight_decay=0.0, betas=(0.9, 0.99), warmup_steps=0)


def load_avatar(ckpt_path: Any, map_location: Any = "cpu") -> AGAMAvatar:
    """Rebuild a trained avatar from an ``agam`` checkpoint alone (its hyper-parameters + weights)."""
    from ..utils.checkpoint import CheckpointError, load_state_dict_checked, load_training_checkpoint

    ckpt = load_training_checkpoint(ckpt_path, map_location)
    hp = ckpt.get("hyper_parameters") or {}
    if "avatar" not in hp or "body" not in hp:
        raise CheckpointError(f"{ckpt_path}: not an AGAM checkpoint (no avatar / body hyper-parameters)")
    avatar = build_avatar(hp["avatar"], hp["body"])
    state = {k[len("avatar."):]: v for k, v in ckpt["state_dict"].items() if k.startswith("avatar.")}
    load_state_dict_checked(avatar, state, ckpt_path, "avatar")
    return avatar.eval()


__all__ = ["AGAMSystem", "load_avatar"]
