"""Training of the pose estimator on a render bank (plain PyTorch loop; minutes on a CPU).

Objective (all ours): soft-label cross-entropy over the viewpoint direction bins, ``1 - cos`` of the
roll error, the MSE of the θ-basis coefficients (unit-variance by construction) and the L1 error
of the 22 keypoints of the posed body (mm / 10, so 10 mm costs 1). Augmentations: a random roll
of the input about its centre (the viewpoint's roll changes with it, exactly for the optical axis
through the image centre) and a random colour gain and gamma on the animal only (the photo's
animal differs in colour from the renders; the white background stays).
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass
from typing import Any, Dict, List, Optional

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor

from .estimator import PoseEstimator, posed_body
from .viewpoint import angle_between, roll_matrix, soft_labels, split_viewpoint

log = logging.getLogger(__name__)


@dataclass
class PoseTrainConfig:
    """``steps`` of ``batch_size``; AdamW ``lr`` with cosine decay; loss weights ``w_*``;
    augmentation ``roll_deg`` (uniform ±) and ``color_gain`` (± per channel), ``gamma`` (±)."""

    steps: int = 4000
    batch_size: int = 32
    lr: float = 2e-3
    weight_decay: float = 1e-4
    w_direction: float = 1.0
    w_roll: float = 1.0
    w_theta: float = 0.1
    w_keypoints: float = 1.0
    roll_deg: float = 20.0
    color_gain: float = 0.3
    gamma: float = 0.3
    seed: int = 0
    log_every: int = 250


def bank_tensors(bank: Dict[str, np.ndarray]) -> Dict[str, Tensor]:
    """Float views of a bank: ``rgb`` (N,S,S,3), ``mask`` (N,S,S,1) in [0,1], ``R`` (N,3,3) and the
    per-view ``keypoints`` (N,22,3), ``theta`` (N,J,3), ``bone_lengths`` (N,NB)."""
    from ..cameras.rigs import look_at

    d = torch.from_numpy(bank["direction"]).float()
    vf = torch.from_numpy(bank["view_frame"]).long()
    R, _ = look_at(d)
    return {"rgb": torch.from_numpy(bank["rgb"]), "mask": torch.from_numpy(bank["mask"]), "R": R, "direction": d,
            "keypoints": torch.from_numpy(bank["keypoints"])[vf], "theta": torch.from_numpy(bank["theta"])[vf],
            "bone_lengths": torch.from_numpy(bank["bone_lengths"])[vf]}


def batch_images(t: Dict[str, Tensor], idx: Tensor):
    """(rgb (B,S,S,3), mask (B,S,S,1)) float in [0,1] of bank rows ``idx``."""
    return t["rgb"][idx].float() / 255.0, t["mask"][idx].float().unsqueeze(-1) / 255.0


def augment(rgb: Tensor, mask: Tensor, R: Tensor, cfg: PoseTrainConfig, g: torch.Generator):
    """Random roll and colour of a batch; returns (rgb, mask, R) with R rolled like the image."""
    B = rgb.shape[0]
    if cfg.roll_deg > 0:
        a = (torch.rand(B, generator=g) * 2 - 1) * math.radians(cfg.roll_deg)
        c, s = torch.cos(a), torch.sin(a)
        # output pixel p' = Q p (Q = camera roll by a); sample the input at Q^T p'
        theta = torch.stack([torch.stack([c, s, torch.zeros_like(c)], -1),
                             torch.stack([-s, c, torch.zeros_like(c)], -1)], 1)
        grid = F.affine_grid(theta, (B, 4, rgb.shape[1], rgb.shape[2]), align_corners=False)
        x = torch.cat([rgb.permute(0, 3, 1, 2) - 1.0, mask.permute(0, 3, 1, 2)], 1)   # white bg -> 0 padding
        x = F.grid_sample(x, grid, mode="bilinear", padding_mode="zeros", align_corners=False)
        rgb, mask = (x[:, :3] + 1.0).permute(0, 2, 3, 1).clamp(0, 1), x[:, 3:].permute(0, 2, 3, 1).clamp(0, 1)
        R = roll_matrix(a) @ R
    if cfg.color_gain > 0 or cfg.gamma > 0:
        gain = 1 + (torch.rand(B, 1, 1, 3, generator=g) * 2 - 1) * cfg.color_gain
        gam = torch.exp((torch.rand(B, 1, 1, 1, generator=g) * 2 - 1) * cfg.gamma)
        fg = (rgb.clamp(1e-4, 1) ** gam * gain).clamp(0, 1)
        rgb = mask * fg + (1 - mask) * rgb
    return rgb, mask, R


def losses(net: PoseEstimator, body: Any, out: Dict[str, Tensor], R: Tensor, theta: Tensor, bones: Tensor,
           keypoints: Tensor, cfg: PoseTrainConfig, center: str, mm_to_unit: float) -> Dict[str, Tensor]:
    """The weighted terms (and ``total``) for raw outputs ``out`` against truth (R (B,3,3), θ, bone
    lengths, keypoints (B,22,3) scene units)."""
    d, roll = split_viewpoint(R)
    target = soft_labels(d, net.bins, net.sigma_deg)
    l_dir = -(target * F.log_softmax(out["direction_logits"], -1)).sum(-1).mean()
    r = F.normalize(out["roll"], dim=-1)
    l_roll = (1 - (r[:, 0] * torch.cos(roll) + r[:, 1] * torch.sin(roll))).mean()
    coeff = net.theta_coefficients(theta)
    l_theta = F.mse_loss(out["theta_coeffs"], coeff)
    pb = posed_body(body, net.theta_from_coeffs(out["theta_coeffs"]), out["bone_lengths"], center, mm_to_unit)
    l_kp = (pb["keypoints"] - keypoints).norm(dim=-1).mean() / mm_to_unit / 10.0
    terms = {"direction": cfg.w_direction * l_dir, "roll": cfg.w_roll * l_roll, "theta": cfg.w_theta * l_theta,
             "keypoints": cfg.w_keypoints * l_kp}
    terms["total"] = sum(terms.values())
    return terms


@torch.no_grad()
def score(net: PoseEstimator, body: Any, t: Dict[str, Tensor], center: str, mm_to_unit: float,
          batch: int = 256) -> Dict[str, Any]:
    """Per-view viewpoint angle errors (deg) and keypoint errors (mm) of ``net`` on bank tensors ``t``:
    ``angle`` (N,), ``keypoints_pred`` (N,22,3) canonical scene units, ``R_pred`` (N,3,3)."""
    angles, kps, Rs = [], [], []
    for i in range(0, len(t["rgb"]), batch):
        idx = torch.arange(i, min(i + batch, len(t["rgb"])))
        rgb, mask = batch_images(t, idx)
        est = net.estimate(rgb, mask)
        angles.append(angle_between(est.R, t["R"][idx]))
        kps.append(posed_body(body, est.theta, est.bone_lengths, center, mm_to_unit)["keypoints"])
        Rs.append(est.R)
    return {"angle": torch.cat(angles), "keypoints_pred": torch.cat(kps), "R_pred": torch.cat(Rs)}


def train_estimator(net: PoseEstimator, body: Any, bank: Dict[str, np.ndarray], cfg: PoseTrainConfig,
                    center: str = "centroid", mm_to_unit: float = 1.0 / 180.0,
                    val: Optional[Dict[str, np.ndarray]] = None, progress: bool = True) -> List[Dict[str, float]]:
    """Train ``net`` in place; returns the logged history (loss terms, and validation median angle
    and keypoint error when ``val`` is given)."""
    from tqdm import tqdm

    torch.manual_seed(cfg.seed)
    g = torch.Generator().manual_seed(cfg.seed)
    t = bank_tensors(bank)
    tv = bank_tensors(val) if val is not None else None
    net.set_theta_basis(torch.from_numpy(bank["theta"]))
    opt = torch.optim.AdamW(net.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=cfg.lr, total_steps=cfg.steps, pct_start=0.05)
    history: List[Dict[str, float]] = []
    run: Dict[str, float] = {}
    t0 = time.time()
    bar = tqdm(range(cfg.steps), desc="pose estimator", disable=not progress)
    net.train()
    for step in bar:
        idx = torch.randint(0, len(t["rgb"]), (cfg.batch_size,), generator=g)
        rgb, mask = batch_images(t, idx)
        rgb, mask, R = augment(rgb, mask, t["R"][idx], cfg, g)
        out = net(net.network_input(rgb, mask))
        terms = losses(net, body, out, R, t["theta"][idx], t["bone_lengths"][idx], t["keypoints"][idx], cfg, center,
                       mm_to_unit)
        opt.zero_grad(set_to_none=True)
        terms["total"].backward()
        opt.step()
        sched.step()
        for k, v in terms.items():
            run[k] = run.get(k, 0.0) + float(v.detach())
        if (step + 1) % cfg.log_every == 0 or step + 1 == cfg.steps:
            rec = {"step": step + 1, "seconds": round(time.time() - t0, 1),
                   **{k: round(v / cfg.log_every, 4) for k, v in run.items()}}
            if tv is not None:
                s = score(net, body, tv, center, mm_to_unit)
                kp_err = (s["keypoints_pred"] - tv["keypoints"]).norm(dim=-1).mean(-1) / mm_to_unit
                rec.update(val_median_angle=round(float(s["angle"].median()), 2),
                           val_keypoints_mm=round(float(kp_err.median()), 2))
                net.train()
            history.append(rec)
            bar.set_postfix({k: rec[k] for k in ("total", "val_median_angle") if k in rec})
            log.info("pose estimator %s", rec)
            run = {}
    net.eval()
    return history


__all__ = ["PoseTrainConfig", "train_estimator", "score", "bank_tensors", "augment", "losses"]
