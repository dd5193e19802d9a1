"""Pose-estimator checkpoints: weights only, rebuilt from the config they carry.

Layout (``torch.save`` of plain containers, read with ``weights_only=True``)::

    {"format": "moremouse-pose/1",
     "hyper_parameters": {"estimator": {name, ...constructor options}, "body": body config,
                          "center": "centroid" | "origin", "mm_to_unit": float,
                          "input_size": int, "input_fraction": float},
     "state_dict": {...}}
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Dict, Optional

import torch
from torch import nn

from ..errors import MoReMouseError
from ..utils.checkpoint import CheckpointError, load_state_dict_checked, load_torch_file
from ..utils.config import plain_dict
from ..utils.paths import atomic_path

POSE_FORMAT = "moremouse-pose/1"


@dataclass
class LoadedEstimator:
    """A pose estimator ready for inference with the settings its inputs need."""

    net: nn.Module
    body: nn.Module
    center: str
    mm_to_unit: float
    input_size: int
    input_fraction: float
    hyper_parameters: Dict[str, Any]


def save_pose_checkpoint(path: Path, net: nn.Module, hyper_parameters: Dict[str, Any]) -> Path:
    """Write ``net``'s weights and ``hyper_parameters`` atomically to ``path``."""
    state = {k: v.detach().cpu().contiguous() for k, v in net.state_dict().items()}
    with atomic_path(path) as tmp:
        torch.save({"format": POSE_FORMAT, "hyper_parameters": plain_dict(hyper_parameters), "state_dict": state}, tmp)
    return Path(path)


def load_pose_estimator(path: Any, device: str = "cpu") -> LoadedEstimator:
    """The estimator (and its body model) saved at ``path``; one-line :class:`CheckpointError` for a
    file that is not a pose checkpoint or whose weights do not fit its config."""
    from ..registry import build_from_cfg

    ckpt = load_torch_file(path, "pose-estimator checkpoint")
    if not isinstance(ckpt, dict) or ckpt.get("format") != POSE_FORMAT:
        raise CheckpointError(f"{path}: not a moremouse pose-estimator checkpoint (format {POSE_FORMAT!r})")
    hp = ckpt.get("hyper_parameters") or {}
    try:
        body = build_from_cfg("body", hp["body"])
        net = build_from_cfg("pose_estimator", hp["estimator"])
    except KeyError as exc:
        raise CheckpointError(f"{path}: pose checkpoint without {exc} in hyper_parameters") from None
    except (TypeError, ValueError) as exc:
        if isinstance(exc, MoReMouseError):
            raise
        raise CheckpointError(f"{path}: its estimator config does not build here ({exc})") from None
    load_state_dict_checked(net, ckpt["state_dict"], str(path))
    return LoadedEstimator(net=net.to(device).eval(), body=body.to(device), center=str(hp.get("center", "centroid")),
                           mm_to_unit=float(hp.get("mm_to_unit", 1 / 180)), input_size=int(hp.get("input_size", 64)),
                           input_fraction=float(hp.get("input_fraction", 0.75)), hyper_parameters=hp)


def default_pose_checkpoint() -> Optional[Path]:
    """The released pose estimator (``moremouse.weights``), sha256-verified."""
    from ..weights import POSE_DEFAULT, released_checkpoint

    return released_checkpoint(POSE_DEFAULT)


__all__ = ["POSE_FORMAT", "LoadedEstimator", "save_pose_checkpoint", "load_pose_estimator", "default_pose_checkpoint"]
