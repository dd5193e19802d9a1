"""Measurement 1 of :mod:`.diagnostics` along a training run: the blank- and shuffled-input gaps
(PSNR / IoU, real − control, 95% intervals over scenes) of every checkpoint against its step, and
the wall time at that step when the run's metrics.csv logs one."""

from __future__ import annotations

import logging
import re
from pathlib import Path
from typing import Any, Dict, List, Optional, Tuple

from ..utils.checkpoint import load_training_checkpoint
from .diagnostics_inputs import collect_predictions, evenly_spaced, input_dependence, make_dataset

log = logging.getLogger("moremouse.diagnostics")


def list_checkpoints(ckpt_dir: Path) -> List[Tuple[int, Path]]:
    """(step, path) of every ``*.ckpt``, sorted by step, one per step: the step comes from the
    name (``step0000250.ckpt``) or, for ``last*.ckpt``, from ``global_step`` inside; a periodic
    checkpoint wins over a ``last`` one of the same step."""
    by_step: Dict[int, Path] = {}
    for p in sorted(Path(ckpt_dir).glob("*.ckpt"), key=lambda q: (q.stem.startswith("last"), q.name)):
        m = re.search(r"step[=_-]?(\d+)", p.stem)
        if m:
            step = int(m.group(1))
        else:
            step = int(load_training_checkpoint(p).get("global_step", -1))
        by_step.setdefault(step, p)
    return sorted(by_step.items())


_TIME_COLUMNS = ("time", "wall_time", "walltime", "timestamp", "elapsed", "elapsed_s")


def wall_clock(run_dir: Path) -> Optional[Tuple[List[float], List[float]]]:
    """(steps, seconds since the first logged row) from the run's ``csv/version_*/metrics.csv``
    when a column is a time (``time``, ``wall_time``, ``timestamp``, ``…/time``, …); else None."""
    import csv

    rows: List[Tuple[float, float]] = []
    for path in sorted(Path(run_dir).glob("csv/version_*/metrics.csv")):
        with open(path, newline="") as f:
            reader = csv.DictReader(f)
            col = next((c for c in reader.fieldnames or [] if c.split("/")[-1].lower() in _TIME_COLUMNS), None)
            for r in reader if col else []:
                try:
                    rows.append((float(r["step"]), float(r[col])))
                except (KeyError, TypeError, ValueError):
                    continue
    if len(rows) < 2:
        return None
    rows.sort()
    t0 = min(t for _, t in rows)
    return [s for s, _ in rows], [t - t0 for _, t in rows]


def _gap(comp: Optional[Dict[str, Any]]) -> Dict[str, Any]:
    return {"mean_diff": comp["mean_diff"], "ci95": comp["ci95"]} if comp else {"mean_diff": None, "ci95": None}


def training_curve(run_dir: Path, data_root: Path, settings: Dict[str, Any], scenes: int = 4,
                   resolution: Optional[int] = None) -> Dict[str, Any]:
    """Measurement 1 (PSNR / IoU gaps only) for every checkpoint in ``run_dir/checkpoints``.

    Returns ``{"scenes", "points": [{"step", "checkpoint", "psnr_real", "iou_real", "blank" |
    "shuffled": {"psnr" | "iou": {mean_diff, ci95}}, "wall_s" (only with a time column)}],
    "seconds_per_step" (only with a time column)}``."""
    import numpy as np

    from ..baselines.moremouse_method import load_network

    ckpts = list_checkpoints(Path(run_dir) / "checkpoints")
    if not ckpts:
        raise FileNotFoundError(f"{run_dir}/checkpoints holds no *.ckpt")
    ds = make_dataset(data_root, "eval", settings)
    indices = evenly_spaced(len(ds), scenes)
    clock = wall_clock(run_dir)
    points = []
    for step, path in ckpts:
        dep = input_dependence(collect_predictions(load_network(str(path)), ds, indices, resolution))
        point = {"step": step, "checkpoint": path.name, "psnr_real": dep["real"]["psnr"],
                 "iou_real": dep["real"]["iou"]}
        for c in ("blank", "shuffled"):
            point[c] = {k: _gap(dep[c]["real_minus_control"][k]) for k in ("psnr", "iou")}
        if clock:
            point["wall_s"] = float(np.interp(step, *clock))
        points.append(point)
        log.info("curve: step %d blank ΔPSNR %s shuffled ΔPSNR %s", step, point["blank"]["psnr"]["mean_diff"],
                 point["shuffled"]["psnr"]["mean_diff"])
    out: Dict[str, Any] = {"scenes": [int(ds.indices[k]) for k in indices], "points": points}
    if clock and clock[0][-1] > clock[0][0]:
        out["seconds_per_step"] = (clock[1][-1] - clock[1][0]) / (clock[0][-1] - clock[0][0])
    return out
