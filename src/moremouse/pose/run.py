"""``moremouse-train-pose``'s training run: render the banks, train the estimator, write the
checkpoint (:mod:`.checkpoint`) and ``history.json`` (logged loss terms and validation figures).
Held-out scoring against the references is :mod:`moremouse.evaluation.pose_eval`.
"""

from __future__ import annotations

import logging
import time
from dataclasses import asdict, replace
from pathlib import Path
from typing import Any, Dict, List

import numpy as np

from ..errors import ConfigError
from ..utils.config import dataclass_from, plain_dict
from ..utils.files import write_json as _write_json
from .bank import BankSpec, load_or_build_bank
from .checkpoint import save_pose_checkpoint
from .train import PoseTrainConfig, train_estimator

log = logging.getLogger(__name__)


def write_json(path: Path, obj: Any) -> None:
    """Reports (numpy scalars as floats), atomically."""
    _write_json(path, obj, default=float)


def concat_banks(banks: List[Dict[str, np.ndarray]]) -> Dict[str, np.ndarray]:
    """One bank of several (their per-frame arrays stacked, ``view_frame`` offset to match)."""
    if len(banks) == 1:
        return banks[0]
    out: Dict[str, np.ndarray] = {}
    offset = 0
    keys = [k for k in banks[0] if all(k in b for b in banks)]    # K_pre may be absent from cached banks
    parts: Dict[str, List[np.ndarray]] = {k: [] for k in keys}
    for b in banks:
        for k in keys:
            parts[k].append(b[k] + offset if k == "view_frame" else b[k])
        offset += len(b["frames"])
    for k, v in parts.items():
        out[k] = np.concatenate(v)
    return out


def _plain_list(x: Any) -> List[Any]:
    if x is None:
        return []
    from omegaconf import ListConfig, OmegaConf

    if isinstance(x, ListConfig):
        return OmegaConf.to_container(x, resolve=True)
    if not isinstance(x, (list, tuple)):
        raise ConfigError(f"extra_sources must be a list of {{pose_prior, max_frames, views_per_frame}}, got {type(x).__name__}")
    return [plain_dict(e) for e in x]


def extra_banks(extra: Any, generation: Dict[str, Any], body_cfg: Dict[str, Any], spec: BankSpec,
                progress: bool) -> List[Dict[str, np.ndarray]]:
    """Banks of further pose sources (``extra_sources``: a list of ``{pose_prior: {...}, max_frames,
    views_per_frame}``), rendered by the same body, texture and renderer from their training thirds."""
    banks = []
    for i, e in enumerate(_plain_list(extra)):
        e = plain_dict(e)
        prior = plain_dict(e.pop("pose_prior", None))
        if not prior:
            raise ConfigError(f"extra_sources[{i}] needs a pose_prior config")
        bad = set(e) - {"max_frames", "views_per_frame"}
        if bad:
            raise ConfigError(f"extra_sources[{i}]: unknown keys {sorted(bad)}; known max_frames, views_per_frame, pose_prior")
        sub = replace(spec, max_frames=e.get("max_frames", spec.max_frames),
                      views_per_frame=int(e.get("views_per_frame", spec.views_per_frame)))
        banks.append(load_or_build_bank(generation, body_cfg, prior, sub, None, progress))
    return banks


def run_pose_training(cfg: Dict[str, Any], generation: Dict[str, Any], body_cfg: Dict[str, Any],
                      prior_cfg: Dict[str, Any], out: Path, progress: bool = True, val_frames: int = 48,
                      source: Any = None) -> Dict[str, Any]:
    """Train the estimator described by ``cfg`` (keys ``estimator``, ``bank``, ``train``) on the
    dense-view scene source of ``generation`` / ``body_cfg`` / ``prior_cfg``; validation figures in
    the history come from ``val_frames`` held-out frames at the 4 evaluation views. Returns
    ``{out, seconds, net, body, source, bank, spec, center, mm_to_unit}``."""
    from ..data.generate import build_source
    from ..registry import build_from_cfg

    cfg = plain_dict(cfg)
    spec = dataclass_from(BankSpec, cfg.get("bank"), "bank")
    tcfg = dataclass_from(PoseTrainConfig, cfg.get("train"), "train")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    source = source if source is not None else build_source(generation, body_cfg, prior_cfg, "cpu")
    center = str((generation.get("source") or {}).get("center", "origin"))
    mm_to_unit = float(source.mm_to_unit)
    body = source.body
    est_cfg = {**plain_dict(cfg["estimator"]), "num_joints": body.num_joints, "num_bone_params": body.num_bone_params,
               "input_size": spec.input_size}
    net = build_from_cfg("pose_estimator", est_cfg)
    bank = concat_banks([load_or_build_bank(generation, body_cfg, prior_cfg, spec, source, progress),
                         *extra_banks(cfg.get("extra_sources"), generation, body_cfg, spec, progress)])
    val = load_or_build_bank(generation, body_cfg, prior_cfg,
                             BankSpec(split="eval", max_frames=val_frames, views=["front", "back", "left", "right"],
                                      render_size=spec.render_size, input_size=spec.input_size,
                                      input_fraction=spec.input_fraction, seed=1), source, progress, cameras=True)
    t0 = time.time()
    history = train_estimator(net, body, bank, tcfg, center, mm_to_unit, val=val, progress=progress)
    seconds = time.time() - t0
    hp = {"estimator": est_cfg, "body": body_cfg, "data": {"generation": generation, "pose_prior": prior_cfg},
          "center": center, "mm_to_unit": mm_to_unit,
          "input_size": spec.input_size, "input_fraction": spec.input_fraction,
          "training": {"bank": asdict(spec), "train": asdict(tcfg), "seconds": round(seconds, 1),
                       "extra_sources": _plain_list(cfg.get("extra_sources")),
                       "bank_views": int(len(bank["rgb"])), "bank_frames": int(len(bank["frames"]))}}
    save_pose_checkpoint(out / "pose_estimator.pt", net, hp)
    write_json(out / "history.json", history)
    return {"out": str(out), "seconds": round(seconds, 1), "net": net, "body": body, "source": source, "bank": bank,
            "spec": spec, "center": center, "mm_to_unit": mm_to_unit}


__all__ = ["run_pose_training", "write_json", "concat_banks", "extra_banks"]
