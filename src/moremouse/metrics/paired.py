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


def paired_difference(main: Sequence[float], other: Sequence[float], higher_is_better: bool = True,
                      groups: Optional[Sequence] = None) -> Optional[Dict]:
    """Per-view ``main - other`` -> ``{mean_diff, ci95: [lo, hi], wins, ties, n, n_groups}`` (None
    when empty).

    ``wins`` counts views where ``main`` is better (by the metric's direction). ``ci95`` is the
    normal-approximation interval mean ± 1.96·s/√k, s the standard deviation of the k group means
    of the differences (``groups``: one label per view, e.g. the scene; views of one frame share
    their input image, so they are not independent); without groups every view is its own group.
    Non-finite pairs (e.g. PSNR of identical images) are left out.
    """
    if len(main) != len(other) or (groups is not None and len(groups) != len(main)):
        raise ValueError(f"paired_difference: {len(main)} and {len(other)} values"
                         f"{'' if groups is None else f', {len(groups)} group labels'}; methods must share the views")
    labels = range(len(main)) if groups is None else groups
    pairs = [(g, a - b) for g, a, b in ((g, _num(x), _num(y)) for g, x, y in zip(labels, main, other))
             if a is not None and b is not None]
    if not pairs:
        return None
    diffs = [d for _, d in pairs]
    by_group: Dict = {}
    for g, d in pairs:
        by_group.setdefault(g, []).append(d)
    means = [sum(v) / len(v) for v in by_group.values()]
    k = len(means)
    m = sum(means) / k
    sd = math.sqrt(sum((x - m) ** 2 for x in means) / (k - 1)) if k > 1 else 0.0
    half = 1.96 * sd / math.sqrt(k)
    mean = sum(diffs) / len(diffs)  # equals m when every group has as many views
    sign = 1.0 if higher_is_better else -1.0
    return {"mean_diff": mean, "ci95": [mean - half, mean + half],
            "wins": sum(sign * d > 0 for d in diffs), "ties": sum(d == 0 for d in diffs), "n": len(diffs),
            "n_groups": k}


def paired_comparisons(per_view: Mapping[str, Mapping[str, Optional[Sequence[float]]]], main: str,
                       keys: Sequence[str] = METRIC_KEYS) -> Dict[str, Dict[str, Optional[Dict]]]:
    """``{other method: {metric: paired_difference(main, other)}}`` for every method but ``main``;
    the confidence intervals are over scenes when ``per_view[main]`` lists ``views`` as (scene, view)."""
    if main not in per_view:
        raise ValueError(f"paired_comparisons: main method {main!r} not among {sorted(per_view)}")
    views = per_view[main].get("views")
    groups = [v[0] for v in views] if views else None
    out = {}
    for name, vals in per_view.items():
        if name == main:
            continue
        out[name] = {k: (paired_difference(per_view[main][k], vals[k], HIGHER_IS_BETTER[k], groups)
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
                columns = [vals.get(k) or [None] * len(views) for k in keys]  # unmeasured metric: empty cells
                for (scene, view), row in zip(views, zip(*columns)):
                    w.writerow([name, scene, view, *["" if _num(v) is None else repr(float(v)) for v in row]])
    return path


__all__ = ["paired_difference", "paired_comparisons", "paired_markdown", "write_per_view_csv"]
