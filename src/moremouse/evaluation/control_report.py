"""Reporting the input controls (:mod:`.controls`): paired ``real − control`` differences per metric
and the input-blind flag.

A method is **input-blind** with respect to a control when none of its ``real − control``
intervals (95%, over the frames' mean differences) for PSNR, IoU or LPIPS (when measured) lies
entirely on the better side of zero: above zero for PSNR / IoU, below zero for LPIPS (lower is
better). SSIM is reported but does not decide the flag.
"""

from __future__ import annotations

import math
from typing import Any, Dict, List, Mapping, Optional

from ..metrics import METRIC_KEYS, paired_comparisons, paired_markdown
from ..metrics.report import DECIMALS, HIGHER_IS_BETTER, LABELS, markdown_table
from .controls import CONTROLS

#: metrics whose real − control interval can show that a method reads its input
BLIND_KEYS = ("psnr", "iou", "lpips")


def interval_better(comp: Optional[Mapping[str, Any]], higher_is_better: bool = True) -> bool:
    """Whether a paired difference's 95% interval lies entirely on the better side of zero."""
    if not comp:
        return False
    lo, hi = comp["ci95"]
    return lo > 0 if higher_is_better else hi < 0


def beats_control(comp: Mapping[str, Optional[Mapping[str, Any]]], keys=BLIND_KEYS) -> Optional[bool]:
    """True when some ``real − control`` interval of ``keys`` is entirely better than zero; None
    when none of them was measured (nothing to decide on)."""
    measured = [k for k in keys if comp.get(k)]
    if not measured:
        return None
    return any(interval_better(comp[k], HIGHER_IS_BETTER[k]) for k in measured)


def _finite(v: Any) -> Optional[float]:
    try:
        f = float(v)
    except (TypeError, ValueError):
        return None
    return f if math.isfinite(f) else None


def summarize_controls(real_per_view: Mapping[str, Any], controls: Mapping[str, Mapping[str, Any]]
                       ) -> Dict[str, Dict[str, Any]]:
    """``controls``: ``{control: summary with per_view}`` (as :func:`evaluate_methods` returns them).

    Returns ``{control: {psnr, ssim, lpips, iou (control means, null when non-finite), count,
    real_minus_control: {metric: paired difference | None}, input_blind: bool | None}}``."""
    views = real_per_view.get("views")
    for name, c in controls.items():
        if c["per_view"].get("views") != views:
            raise ValueError(f"input control {name!r} was scored on other views than the real input")
    comps = paired_comparisons({"real": real_per_view, **{n: c["per_view"] for n, c in controls.items()}}, "real")
    out = {}
    for name, c in controls.items():
        beats = beats_control(comps[name])
        out[name] = {**{k: _finite(c.get(k)) for k in METRIC_KEYS}, "count": c.get("count"),
                     "real_minus_control": comps[name], "input_blind": None if beats is None else not beats}
    return out


def _deltas(comp: Mapping[str, Optional[Mapping[str, Any]]]) -> str:
    parts = []
    for k in BLIND_KEYS:
        c, d = comp.get(k), DECIMALS[k]
        if c:
            parts.append(f"Δ{LABELS[k]} {c['mean_diff']:+.{d}f} [{c['ci95'][0]:+.{d}f}, {c['ci95'][1]:+.{d}f}]")
    return ", ".join(parts) or "no PSNR / IoU / LPIPS measured"


def flag_lines(label: str, input_controls: Mapping[str, Mapping[str, Any]]) -> List[str]:
    """One markdown line per control: the input-blind flag in bold, or that the method beats it."""
    lines = []
    for name, c in input_controls.items():
        what = f"its {name}-input control ({_deltas(c['real_minus_control'])}; real − {name})"
        if c["input_blind"] is None:
            lines.append(f"- input use undecided: {label} vs {what}")
        elif c["input_blind"]:
            lines.append(f"- **input-blind**: {label} does not beat {what}")
        else:
            lines.append(f"- input used: {label} beats {what}")
    return lines


def controls_markdown(results: Mapping[str, Mapping[str, Any]]) -> List[str]:
    """The summary.md section: per method with ``input_controls``, its flags, the means with the
    real and the control inputs, and the paired ``real − control`` table. Empty when none."""
    with_controls = {n: r for n, r in results.items() if r.get("input_controls")}
    if not with_controls:
        return []
    lines = ["## Input controls", "",
             "Every method that reads its image is also scored with " +
             "; ".join(f"**{n}**: {what}" for n, what in CONTROLS.items()) +
             ". Flagged **input-blind** when no real − control interval of " +
             " / ".join(LABELS[k] for k in BLIND_KEYS) + " (95% over frames) lies entirely on the better side of "
             "zero.", ""]
    for name, r in with_controls.items():
        ctrl = r["input_controls"]
        label = f"{r.get('label', name)} (`{name}`)"
        means = {"real input": r, **{f"{c} input": v for c, v in ctrl.items()}}
        lines += [f"### {name}", "", *flag_lines(label, ctrl), "", markdown_table(means),
                  paired_markdown({f"{c} input": v["real_minus_control"] for c, v in ctrl.items()},
                                  f"{name} (real input)"), ""]
    return lines


def flagged_methods(results: Mapping[str, Mapping[str, Any]]) -> Dict[str, List[str]]:
    """``{method: [controls it is input-blind for]}`` for the methods flagged at least once."""
    out = {}
    for name, r in results.items():
        blind = [c for c, v in (r.get("input_controls") or {}).items() if v.get("input_blind")]
        if blind:
            out[name] = blind
    return out


__all__ = ["BLIND_KEYS", "interval_better", "beats_control", "summarize_controls", "flag_lines",
           "controls_markdown", "flagged_methods"]
