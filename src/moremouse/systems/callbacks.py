"""Training guards: stop a run whose loss or weights stop being finite.

A non-finite loss (``optim.lr=inf``, an exploding term) used to train on in NaNs, save NaN
checkpoints and exit 0. :class:`StopOnNonFinite` checks the loss before each backward pass and the
weights after each optimizer step, and raises :class:`TrainingDivergedError` (one line naming the
step and the loss terms that are not finite) *before* the checkpoint callback of that step runs
(Lightning runs checkpoint callbacks last), so every checkpoint on disk, ``last.ckpt`` included,
holds finite weights: the last one written before the divergence.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Dict, List, Mapping

import lightning as L
import torch
from lightning.pytorch.callbacks import Callback

from ..errors import MoReMouseError


class TrainingDivergedError(MoReMouseError):
    """The loss or the weights became NaN / infinite; the run was stopped."""


def _value(x: Any) -> float:
    return float(x.detach().float().reshape(-1)[0]) if isinstance(x, torch.Tensor) else float(x)


def nonfinite_terms(metrics: Mapping[str, Any], prefix: str = "train/") -> Dict[str, float]:
    """``{term: value}`` of the logged ``prefix`` metrics (loss terms) that are NaN or infinite."""
    out: Dict[str, float] = {}
    for key, val in metrics.items():
        if not key.startswith(prefix):
            continue
        try:
            v = _value(val)
        except (TypeError, ValueError):
            continue
        if not math.isfinite(v):
            out[key[len(prefix):]] = v
    return out


def weights_finite(module: torch.nn.Module) -> bool:
    """All parameters finite (one device sync: per-tensor sums stacked; NaN and inf propagate)."""
    sums = [p.detach().float().sum() for p in module.parameters()]
    return bool(torch.isfinite(torch.stack(sums)).all()) if sums else True


class StopOnNonFinite(Callback):
    """Raise :class:`TrainingDivergedError` on a non-finite loss or non-finite weights.

    Args:
        check_weights: also check the parameters after every optimizer step (a finite loss with an
            infinite learning rate gives infinite weights, which the step's checkpoint would save).
        last_ckpt: the path the message names as the checkpoint to go back to.
    """

    def __init__(self, check_weights: bool = True, last_ckpt: Any = None) -> None:
        self.check_weights = bool(check_weights)
        self.last_ckpt = last_ckpt

    def _stop(self, trainer: L.Trainer, bad: bool) -> bool:
        # every rank stops together (a rank that raised alone would leave the others waiting in DDP)
        return bool(trainer.strategy.reduce_boolean_decision(bool(bad), all=False))

    def _where(self) -> str:
        if self.last_ckpt is not None and Path(self.last_ckpt).is_file():
            return f"nothing of it was saved: {self.last_ckpt} holds the last finite weights"
        return "nothing of it was saved (no checkpoint had been written yet)"

    def on_before_backward(self, trainer: L.Trainer, pl_module: L.LightningModule, loss: torch.Tensor) -> None:
        bad = not bool(torch.isfinite(loss.detach()).all())
        if not self._stop(trainer, bad):
            return
        terms = nonfinite_terms(trainer.callback_metrics)
        named: List[str] = [f"{k}={v}" for k, v in terms.items() if k != "loss"]
        what = ", ".join(named) if named else f"loss={_value(loss) if bad else 'non-finite on another rank'}"
        raise TrainingDivergedError(
            f"training stopped at step {trainer.global_step}: non-finite loss ({what}); {self._where()}. "
            "Lower optim.lr, check the loss weights, or try trainer.gradient_clip_val")

    def on_train_batch_end(self, trainer: L.Trainer, pl_module: L.LightningModule, outputs: Any, batch: Any,
                           batch_idx: int) -> None:
        if not self.check_weights:
            return
        if self._stop(trainer, not weights_finite(pl_module)):
            raise TrainingDivergedError(
                f"training stopped at step {trainer.global_step - 1}: its optimizer step made the weights non-finite "
                f"(the loss was finite); {self._where()}. Lower optim.lr or set trainer.gradient_clip_val")


__all__ = ["StopOnNonFinite", "TrainingDivergedError", "nonfinite_terms", "weights_finite"]
