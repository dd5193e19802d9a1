"""``moremouse-train experiment=agam``: train the avatar on a capture, then score its held-out views.

Called by :mod:`moremouse.cli.train` (which checks the config and holds the run folder) when
``system: agam``. Writes into the run folder: checkpoints/ (periodic + last.ckpt, resumable with
``ckpt_path=RUN/checkpoints/last.ckpt``), csv/ logs, val_images/ (rendered | ground truth per
held-out view) and eval/summary.{json,md} + per_view.csv + views.png. AGAM has one training stage
(no DMTet stage); its time is printed as ``stage1_s`` like the MoReMouse stage 1.
"""

from __future__ import annotations

import logging
import time
from pathlib import Path
from typing import Any, Dict

import torch

from ..body.base import PoseParams
from ..utils.config import plain_dict
from .data import POSE_KEYS, AvatarDataModule, CaptureFrames
from .evaluate import score_frame, summarise, write_summary

log = logging.getLogger("moremouse.train")


def build_system(cfg: Any, run_dir: Path):
    from .system import AGAMSystem

    ad = plain_dict(cfg.avatar_data)
    return AGAMSystem(avatar=cfg.avatar, body=cfg.body, optim=cfg.optim, views_per_step=int(ad.get("views_per_step", 2)),
                      visuals={"out_dir": str(Path(run_dir) / "val_images")}, avatar_data=ad)


def final_evaluation(system, dm: AvatarDataModule, out_dir: Path, notes: Dict[str, Any]) -> Dict[str, Any]:
    """Every held-out view (held-out frames × all cameras, training frames × held-out cameras), up to
    ``avatar_data.eval_frames`` frames of each kind."""
    from ..perceptual.lpips_net import lpips_or_reason

    lpips, status = lpips_or_reason(dm.cfg.get("lpips_trunk"), allow_random_trunk=False)
    n = dm.cfg.get("eval_frames")
    hold, train = dm.split.holdout_frames, dm.split.train_frames
    if n is not None:
        hold, train = hold[:int(n)], train[::max(1, len(train) // int(n))][:int(n)]
    avatar = system.avatar.eval()
    rows, pics = [], []
    for frames, is_hold in ((hold, True), (train, False)):
        if not frames:
            continue
        ds = CaptureFrames(dm.root, frames, dm.background)
        for i in range(len(ds)):
            item = ds[i]
            pose = PoseParams(**{k: item[k][None] for k in POSE_KEYS})
            r, p = score_frame(avatar, pose, dm.cameras, item["images"], item["masks"], list(range(len(dm.cameras))),
                               is_hold, dm.split.holdout_cameras, item["frame_id"], lpips)
            rows += r
            pics += [x for x, rr in zip(p, r) if rr["group"] != "novel_pose"][:2]
    summary = {**notes, "lpips_status": status if lpips is not None else f"absent: {status}",
               "groups": summarise(rows), "split": dm.split.to_dict(), "capture": str(dm.root)}
    paths = write_summary(out_dir, summary, rows, pics)
    return {"groups": summary["groups"], **paths}


def run_agam(cfg: Any, run_dir: Path) -> Dict[str, Any]:
    """Train (or resume) the avatar into ``run_dir`` and evaluate it; returns a result dict."""
    import lightning as L

    from ..systems.factory import build_trainer

    L.seed_everything(int(cfg.seed), workers=True)
    av = plain_dict(cfg.avatar)
    dm = AvatarDataModule(cfg.avatar_data, cfg.body, cfg.pose_prior, str(cfg.paths.data_dir),
                          background=av.get("background"))
    t0 = time.perf_counter()
    dm.prepare_data()
    dm.setup("fit")
    log.info("capture ready at %s (%.1f s): %s", dm.root, time.perf_counter() - t0, dm.split.to_dict())
    system = build_system(cfg, run_dir)
    system.cameras, system.split = dm.cameras, dm.split
    log.info("avatar: %d Gaussians (UV %d², %d texels), %d parameters", system.avatar.num_gaussians, system.avatar.U,
             system.avatar.layout.num_texels, sum(p.numel() for p in system.parameters() if p.requires_grad))
    trainer = build_trainer(cfg, str(run_dir))
    t0 = time.perf_counter()
    trainer.fit(system, datamodule=dm, ckpt_path=cfg.get("ckpt_path"))
    result: Dict[str, Any] = {"run_dir": str(run_dir), "global_step": int(trainer.global_step),
                              "stage1_s": round(time.perf_counter() - t0, 1), "gaussians": system.avatar.num_gaussians}
    print(f"[train] stage1_s={result['stage1_s']} (avatar, {result['global_step']} steps)")
    if cfg.get("final_eval", True) and trainer.is_global_zero:
        t0 = time.perf_counter()
        notes = {"experiment": cfg.get("experiment_name", "custom"), "global_step": int(trainer.global_step),
                 "loss_terms": ",".join(f"{k}={v}" for k, v in system.criterion.active_weights.items()),
                 "lpips_loss": system.criterion.lpips_status}
        with torch.no_grad():
            ev = final_evaluation(system, dm, Path(run_dir) / "eval", notes)
        result["eval"], result["eval_s"] = ev, round(time.perf_counter() - t0, 1)
        for g, e in ev["groups"].items():
            print(f"[eval] {g}: " + " ".join(f"{k}={e.get(k)}" for k in ("views", "psnr", "ssim", "lpips", "iou")))
        print(f"[eval] wrote {ev['summary']} and {ev['summary_md']}")
    print(f"run directory: {run_dir}")
    return result


__all__ = ["build_system", "final_evaluation", "run_agam"]
