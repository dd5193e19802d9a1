"""Capture and restore every RNG a training run draws from, so `ckpt_path=` resumes exactly."""

from __future__ import annotations

import random
from typing import Any, Dict

import numpy as np
import torch


def get_rng_state() -> Dict[str, Any]:
    # plain Python containers only, so checkpoints load with torch.load(weights_only=True)
    name, keys, pos, has_gauss, cached = np.random.get_state()
    state = {"python": random.getstate(), "numpy": [name, keys.tolist(), int(pos), int(has_gauss), float(cached)],
             "torch": torch.get_rng_state()}
    if torch.cuda.is_available():
        state["cuda"] = torch.cuda.get_rng_state_all()
    return state


def set_rng_state(state: Dict[str, Any]) -> None:
    if not state:
        return
    random.setstate(state["python"])
    name, keys, pos, has_gauss, cached = state["numpy"]
    np.random.set_state((name, np.asarray(keys, dtype=np.uint32), pos, has_gauss, cached))
    torch.set_rng_state(torch.as_tensor(state["torch"], dtype=torch.uint8))
    if "cuda" in state and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])


class RngCheckpointMixin:
    """LightningModule checkpoint hooks (put before ``L.LightningModule`` in the bases): every RNG
    stream travels with the checkpoint under ``moremouse_rng``, so a resumed run draws the same."""

    def on_save_checkpoint(self, checkpoint: Dict[str, Any]) -> None:
        checkpoint["moremouse_rng"] = get_rng_state()

    def on_load_checkpoint(self, checkpoint: Dict[str, Any]) -> None:
        set_rng_state(checkpoint.get("moremouse_rng"))
