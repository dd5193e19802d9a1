"""Two-stage training (paper: 60 NeRF epochs, then 100 DMTet epochs): stage configs, run layout,
stage-2 initialisation from the stage-1 weights and the overlap check of that initialisation.

Run layout: stage 1 writes ``RUN/checkpoints`` (and ``RUN/csv``, ``RUN/val_images``) as a
one-stage run does; stage 2 writes the same under ``RUN/stage2/``. The evaluation of both stages
goes to ``RUN/eval``. ``ckpt_path`` of either stage resumes that stage (a stage-2 checkpoint skips
stage 1).
"""

from __future__ import annotations

import copy
import logging
from pathlib import Path
from typing import Any, Dict, Optional

import torch
from omegaconf import DictConfig, OmegaConf, open_dict
from torch import nn
from ..errors import ConfigError

log = logging.getLogger(__name__)

STAGE2_DIR = "stage2"
#: the stage-2 blocks merged over the stage-1 config of the same name (``model.renderer`` is
#: replaced, not merged: the NeRF and DMTet renderers take different options)
MERGED = ("model", "loss", "optim", "trainer", "checkpoint")


def stage2_enabled(cfg: DictConfig) -> bool:
    node = cfg.get("stage2")
    return bool(node is not None and node.get("enabled", False))


def stage2_config(cfg: DictConfig) -> DictConfig:
    """The full config of the explicit-mesh stage: ``cfg`` with its ``stage2`` blocks merged in."""
    if not stage2_enabled(cfg):
        raise ValueError("this config has no enabled explicit-mesh stage (stage2.enabled is false)")
    s2 = OmegaConf.to_container(cfg.stage2, resolve=True)
    unknown = set(s2) - {"enabled", *MERGED}
    if unknown:
        raise ConfigError(f"stage2: unknown keys {sorted(unknown)}; expected enabled, {', '.join(MERGED)}")
    out = copy.deepcopy(cfg)
    for key in MERGED:
        block = s2.get(key)
        if not block:
            continue
        base = OmegaConf.to_container(cfg[key], resolve=True) if cfg.get(key) is not None else {}
        if key == "model" and "renderer" in block:
            base["renderer"] = block.pop("renderer")
        with open_dict(out):
            out[key] = OmegaConf.merge(base, block)
    return out


def checkpoint_stage(ckpt_path: Optional[str]) -> int:
    """1 or 2: the stage a checkpoint path belongs to (``RUN/stage2/checkpoints/*.ckpt`` is stage 2)."""
    if not ckpt_path:
        return 1
    p = Path(ckpt_path)
    return 2 if p.parent.name == "checkpoints" and p.parent.parent.name == STAGE2_DIR else 1


def run_dir_of_checkpoint(ckpt_path: str) -> Optional[Path]:
    """RUN for ``RUN/checkpoints/x.ckpt`` or ``RUN/stage2/checkpoints/x.ckpt``; None otherwise."""
    p = Path(ckpt_path)
    if p.parent.name != "checkpoints":
        return None
    return p.parent.parent.parent if checkpoint_stage(ckpt_path) == 2 else p.parent.parent


def init_stage2(net2: nn.Module, net1: nn.Module) -> None:
    """Copy the stage-1 weights into the stage-2 network (same architecture but the renderer,
    which holds no weights) and zero the deformation head's output layer, so the first DMTet
    surface is the stage-1 level set on the undeformed grid."""
    missing, unexpected = net2.load_state_dict(net1.state_dict(), strict=False)
    if missing or unexpected:
        raise ValueError(f"stage 2 cannot start from the stage-1 weights: missing {missing[:5]}, "
                         f"unexpected {unexpected[:5]}")
    heads = getattr(net2.field, "heads", {})
    if "deformation" in heads:
        last = [m for m in heads["deformation"].modules() if isinstance(m, nn.Linear)][-1]
        with torch.no_grad():
            last.weight.zero_()
            last.bias.zero_()


@torch.no_grad()
def initial_overlap(net1: nn.Module, net2: nn.Module, loader, resolution: int, max_batches: int = 2) -> Dict[str, Any]:
    """Silhouette IoU (opacity > 0.5) between the stage-1 NeRF renders and the first stage-2 DMTet
    renders of the same validation scenes, and each against the ground-truth masks."""
    from .targets import resize_targets, target_cameras

    inter = {"nerf_dmtet": 0.0, "nerf_gt": 0.0, "dmtet_gt": 0.0}
    union = dict.fromkeys(inter, 0.0)
    was = net1.training, net2.training
    net1.eval(), net2.eval()
    n = 0
    try:
        for i, batch in enumerate(loader):
            if i >= max_batches:
                break
            masks = {"gt": resize_targets(batch, resolution)["mask"] > 0.5}
            for name, net in (("nerf", net1), ("dmtet", net2)):
                tri = net.encode(batch["input_rgb"], batch["input_K_pre"], batch["input_t"], batch["input_R"])
                out = net.render_world(tri, target_cameras(batch, resolution), batch["input_R"])
                masks[name] = out["opacity"] > 0.5
            for key in inter:
                a, b = key.split("_")
                inter[key] += float((masks[a] & masks[b]).sum())
                union[key] += float((masks[a] | masks[b]).sum())
            n += batch["input_rgb"].shape[0]
    finally:
        net1.train(was[0]), net2.train(was[1])
    return {"scenes": n, "resolution": resolution,
            **{f"iou_{k}": round(inter[k] / max(union[k], 1.0), 4) for k in inter}}


__all__ = ["STAGE2_DIR", "stage2_enabled", "stage2_config", "checkpoint_stage", "run_dir_of_checkpoint",
           "init_stage2", "initial_overlap"]
