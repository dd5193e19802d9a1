"""Optimiser and LR schedule of the paper: AdamW, linear warm-up, then cosine annealing."""

from __future__ import annotations

import math
from typing import Any, Dict, Iterable, Mapping, Sequence

import torch


def build_optimizer(params: Iterable[torch.nn.Parameter], lr: float, weight_decay: float = 0.05,
                    betas=(0.9, 0.95), eps: float = 1e-8) -> torch.optim.Optimizer:
    return torch.optim.AdamW([p for p in params if p.requires_grad], lr=lr, weight_decay=weight_decay,
                             betas=tuple(betas), eps=eps)


def warmup_cosine_lambda(warmup_steps: int, total_steps: int, min_ratio: float = 0.0):
    """LR multiplier: linear 0→1 over ``warmup_steps``, then cosine 1→``min_ratio`` until ``total_steps``."""
    warmup_steps = max(0, int(warmup_steps))
    total_steps = max(warmup_steps + 1, int(total_steps))

    def f(step: int) -> float:
        if step < warmup_steps:
            return (step + 1) / warmup_steps
        progress = min(1.0, (step - warmup_steps) / (total_steps - warmup_steps))
        return min_ratio + (1 - min_ratio) * 0.5 * (1 + math.cos(math.pi * progress))

    return f


def build_scheduler(optimizer: torch.optim.Optimizer, warmup_steps: int, total_steps: int, min_ratio: float = 0.0):
    return torch.optim.lr_scheduler.LambdaLR(optimizer, warmup_cosine_lambda(warmup_steps, total_steps, min_ratio))


def lightning_optimizers(module: Any, optim_cfg: Mapping[str, Any], *, lr: float, weight_decay: float,
                         betas: Sequence[float], warmup_steps: int) -> Dict[str, Any]:
    """What a LightningModule's ``configure_optimizers`` returns: AdamW over ``module``'s trainable
    parameters and the warm-up + cosine schedule, stepped every optimisation step.

    ``optim_cfg`` keys (the keyword arguments are their defaults): lr, weight_decay, betas,
    warmup_steps, min_lr_ratio [0.0], total_steps [None: ``module.trainer.max_steps``, or when that
    is unset, ``module.trainer.estimated_stepping_batches``]."""
    o = optim_cfg
    opt = build_optimizer(module.parameters(), lr=float(o.get("lr", lr)),
                          weight_decay=float(o.get("weight_decay", weight_decay)), betas=o.get("betas", betas))
    total = o.get("total_steps") or getattr(module.trainer, "max_steps", -1)
    if not total or total < 0:
        total = getattr(module.trainer, "estimated_stepping_batches", 1)
    sched = build_scheduler(opt, int(o.get("warmup_steps", warmup_steps)), int(total),
                            float(o.get("min_lr_ratio", 0.0)))
    return {"optimizer": opt, "lr_scheduler": {"scheduler": sched, "interval": "step"}}
