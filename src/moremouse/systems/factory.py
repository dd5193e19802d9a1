"""Lightning Trainer, loggers and callbacks from the Hydra config (registry keys, no import paths)."""

from __future__ import annotations

import logging
import os
from pathlib import Path
from typing import Any, Dict, List

import lightning as L
from lightning.pytorch.callbacks import Callback, LearningRateMonitor, ModelCheckpoint, TQDMProgressBar
from omegaconf import DictConfig

from ..errors import ConfigError
from ..utils.config import plain_dict as _as_dict
from .callbacks import StopOnNonFinite

log = logging.getLogger(__name__)


def build_loggers(logger_cfg: Any, output_dir: str, resume: bool = False) -> List[Any]:
    """``logger`` group: a mapping of logger entries, each ``{name: csv|tensorboard|wandb, ...}``.

    A fresh run logs to ``version_0``; a resumed run to the next free version, because Lightning's
    CSV logger deletes an existing metrics file and the first part of the run must not be lost."""
    default_version = None if resume else 0
    loggers = []
    for entry in _as_dict(logger_cfg).values():
        entry = dict(entry)
        kind = entry.pop("name")
        save_dir = entry.pop("save_dir", output_dir) or output_dir
        if kind == "csv":
            from lightning.pytorch.loggers import CSVLogger

            loggers.append(CSVLogger(save_dir=save_dir, name="csv", version=entry.pop("version", default_version)))
        elif kind == "tensorboard":
            from lightning.pytorch.loggers import TensorBoardLogger

            loggers.append(TensorBoardLogger(save_dir=save_dir, name="tensorboard",
                                                 version=entry.pop("version", default_version)))
        elif kind == "wandb":
            from lightning.pytorch.loggers import WandbLogger

            offline = bool(entry.pop("offline", True))
            if offline:  # works without a login; `wandb sync <run dir>/wandb` uploads later
                os.environ.setdefault("WANDB_MODE", "offline")
            loggers.append(WandbLogger(save_dir=save_dir, offline=offline, **entry))
        else:
            raise ConfigError(f"unknown logger {kind!r}; known: csv, tensorboard, wandb")
    return loggers


class SaveLastOnTrainEnd(Callback):
    """Write ``last.ckpt`` at the final step too (periodic checkpoints may not fall on it), so
    ``ckpt_path=.../last.ckpt`` always resumes from where the run stopped."""

    def __init__(self, dirpath: Path) -> None:
        self.dirpath = Path(dirpath)

    def on_train_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        trainer.save_checkpoint(str(self.dirpath / "last.ckpt"), weights_only=False)  # full state: resumable


def build_trainer(cfg: DictConfig, output_dir: str, extra_callbacks=()) -> L.Trainer:
    tcfg = _as_dict(cfg.trainer)
    ckpt_cfg = _as_dict(cfg.get("checkpoint"))
    ckpt_dir = Path(output_dir) / "checkpoints"
    callbacks = [
        ModelCheckpoint(dirpath=str(ckpt_dir), filename="step{step:07d}", auto_insert_metric_name=False,
                        every_n_train_steps=int(ckpt_cfg.get("every_n_steps", 500)), save_last=True,
                        enable_version_counter=False,  # a resumed run keeps writing last.ckpt (not last-v1.ckpt)
                        save_top_k=int(ckpt_cfg.get("keep", -1))),
        SaveLastOnTrainEnd(ckpt_dir),
        # stops on a NaN / inf loss or weights before that step's checkpoint is written (callbacks.py)
        StopOnNonFinite(last_ckpt=ckpt_dir / "last.ckpt"),
        *extra_callbacks,
    ]
    if tcfg.get("enable_progress_bar", True):
        callbacks.append(TQDMProgressBar(refresh_rate=int(tcfg.pop("progress_refresh_rate", 10))))
    else:
        tcfg.pop("progress_refresh_rate", None)
    loggers = build_loggers(cfg.get("logger"), output_dir, resume=bool(cfg.get("ckpt_path")))
    if loggers:  # Lightning refuses a learning-rate monitor without a logger (logger=none)
        callbacks.append(LearningRateMonitor(logging_interval="step"))
    return L.Trainer(default_root_dir=output_dir, logger=loggers or False, callbacks=callbacks, **tcfg)
