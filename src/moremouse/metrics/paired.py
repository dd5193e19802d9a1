"""Paired per-view comparisons between methods scored on the same evaluation views.

Means alone hide how consistent a difference is; every method is scored on identical views, so
the per-view differences give a win count and a confidence interval for the mean difference.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path
from typing import Dict, Mapping, Optional, Sequence

from ..utils.paths import atomic_path
from .image import METRIC_KEYS
from .report import DECIMALS, HIGHER_IS_BETTER, LABELS, _num


def paired_difference(main: Sequence[float], other: Sequence[float], higher_is_better: bool = True) -> Optional[Dict]:
    """Per-view ``main - other`` -> ``{mean_diff, ci95: [lo, hi], wins, ties, n}`` (None when empty).

    ``wins`` counts views where ``main`` is better (by the metric's direction); ``ci95`` is the
    normal-approximation interval mean ± 1.96·s/√n. Non-finite pairs (e.g. PSNR of identical
    images) are left out.
    """
    if len(main) != len(other):
        raise ValueError(f"paired_difference: {len(main)} and {len(other)} values; methods must share the views")
    diffs = [a - b for a, b in ((_num(x), _num(y)) for x, y in zip(main, other)) if a is not None and b is not None]
    n = len(diffs)
    if n == 0:
        return None
    mean = sum(diffs) / n
    sd = math.sqrt(sum((d - mean) ** 2 for d in diffs) / (n - 1)) if n > 1 else 0.0
    half = 1.96 * sd / math.sqrt(n)
    sign = 1.0 if higher_is_better else -1.0
    return {"mean_diff": mean, "ci95": [mean - half, mean + half], "wins": sum(sign * d > 0 for d in diffs),
            "ties": sum(d == 0 for d in diffs), "n": n}


def paired_comparisons(per_view: Mapping[str, Mapping[str, Optional[Sequence[float]]]], main: str,
                       keys: Sequence[str] = METRIC_KEYS) -> Dict[str, Dict[str, Optional[Dict]]]:
    """``{other method: {metric: paired_difference(main, other)}}`` for every method but ``main``."""
    if main not in per_view:
        raise ValueError(f"paired_comparisons: main method {main!r} not among {sorted(per_view)}")
    out = {}
    for name, vals in per_view.items():
        if name == main:
            continue
        out[name] = {k: (paired_difference(per_view[main][k], vals[k], HIGHER_IS_BETTER[k])
                         if per_view[main].get(k) and vals.get(k) else None) for k in keys}
    return out


def paired_markdown(comparisons: Mapping[str, Mapping[str, Optional[Dict]]], main: str,
                    keys: Sequence[str] = METRIC_KEYS) -> str:
    """Markdown table: per other method and metric, mean difference [95% CI] and the win count."""
    lines = [f"| {main} vs | " + " | ".join(f"Δ{LABELS[k]} [95% CI], wins" for k in keys) + " |",
             "|" + "---|" * (len(keys) + 1)]
    for name, row in comparisons.items():
        cells = []
        for k in keys:
            c = row.get(k)
            d = DECIMALS[k]
            cells.append("—" if c is None else
                         f"{c['mean_diff']:+.{d}f} [{c['ci95'][0]:+.{d}f}, {c['ci95'][1]:+.{d}f}], {c['wins']}/{c['n']}")
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def write_per_view_csv(path, views: Sequence[Sequence], per_view: Mapping[str, Mapping[str, Optional[Sequence[float]]]],
                       keys: Sequence[str] = METRIC_KEYS) -> Path:
    """One row per (method, view): ``method, scene, view, <metrics>``; ``views`` lists (scene, view)."""
    path = Path(path)
    with atomic_path(path) as tmp:
        with open(tmp, "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(["method", "scene", "view", *keys])
            for name, vals in per_view.items():
                for i, (scene, view) in enumerate(views):
                    row = [(vals.get(k) or [None] * len(views))[i] for k in keys]
                    w.writerow([name, scene, view, *["" if _num(v) is None else repr(float(v)) for v in row]])
    return path


__all__ = ["paired_difference", "paired_comparisons", "paired_markdown", "write_per_view_csv"]
