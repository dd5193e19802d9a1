"""Results tables in the shape of the paper's Table 1 (PSNR / SSIM / LPIPS / IoU), and run summaries.

All writes are atomic (temp file + rename). matplotlib is not a dependency: the bar chart is drawn
with PIL.
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path
from typing import Dict, List, Mapping, Optional, Sequence

from ..utils.paths import atomic_path
from .embedding import EMBEDDING_KEYS
from .image import METRIC_KEYS

#: the four image metrics, then the embedding scores of :mod:`.embedding` (PSNR inside the mask,
#: correspondence error in mm)
HIGHER_IS_BETTER = {"psnr": True, "ssim": True, "lpips": False, "iou": True, "emb_psnr": True, "corr_mm": False}
LABELS = {"psnr": "PSNR", "ssim": "SSIM", "lpips": "LPIPS", "iou": "IoU", "emb_psnr": "Emb. PSNR (mask)",
          "corr_mm": "Corr. error (mm)"}
DECIMALS = {"psnr": 3, "ssim": 4, "lpips": 4, "iou": 4, "emb_psnr": 2, "corr_mm": 2}


def _num(v) -> Optional[float]:
    """Finite float or None (missing, null, NaN, inf)."""
    if v is None:
        return None
    try:
        f = float(v)
    except (TypeError, ValueError):
        return None
    return f if math.isfinite(f) else None


def table_keys(results: Mapping[str, Mapping]) -> tuple:
    """The image metrics, plus the embedding scores when any method has them."""
    has_emb = any(r.get(k) is not None for r in results.values() for k in EMBEDDING_KEYS)
    return tuple(METRIC_KEYS) + (tuple(EMBEDDING_KEYS) if has_emb else ())


def _best(results: Mapping[str, Mapping], key: str) -> Optional[float]:
    vals = [x for x in (_num(r.get(key)) for r in results.values()) if x is not None]
    if not vals:
        return None
    return max(vals) if HIGHER_IS_BETTER.get(key, True) else min(vals)


def markdown_table(results: Mapping[str, Mapping], keys: Sequence[str] = METRIC_KEYS) -> str:
    """Markdown table, one row per method, best value per column in bold, '—' when missing."""
    head = "| Method | " + " | ".join(f"{LABELS.get(k, k)} {'↑' if HIGHER_IS_BETTER.get(k, True) else '↓'}"
                                     for k in keys) + " |"
    lines = [head, "|" + "---|" * (len(keys) + 1)]
    best = {k: _best(results, k) for k in keys}
    for method, r in results.items():
        cells = []
        for k in keys:
            v = _num(r.get(k))
            if v is None:
                cells.append("—")
                continue
            s = f"{v:.{DECIMALS.get(k, 4)}f}"
            cells.append(f"**{s}**" if best[k] is not None and v == best[k] else s)
        lines.append(f"| {method} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def bar_chart(results: Mapping[str, Mapping], path: Path, keys: Sequence[str] = METRIC_KEYS) -> None:
    """One panel per metric, one horizontal bar per method (PNG, PIL only)."""
    from PIL import Image, ImageDraw, ImageFont

    methods = list(results)
    font = ImageFont.load_default()
    label_w = 12 + 7 * max((len(m) for m in methods), default=4)
    bar_h, pad, panel_w = 16, 8, 260
    panel_h = 24 + len(methods) * (bar_h + 4) + pad
    W, H = label_w + panel_w + 90, max(1, len(keys)) * panel_h + pad
    img = Image.new("RGB", (W, H), "white")
    dr = ImageDraw.Draw(img)
    palette = [(31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189), (140, 86, 75),
               (227, 119, 194), (127, 127, 127), (188, 189, 34), (23, 190, 207)]
    for pi, k in enumerate(keys):
        y0 = pad + pi * panel_h
        arrow = "higher is better" if HIGHER_IS_BETTER.get(k, True) else "lower is better"
        dr.text((4, y0), f"{LABELS.get(k, k)} ({arrow})", fill="black", font=font)
        vals = [_num(results[m].get(k)) for m in methods]
        top = max([abs(v) for v in vals if v is not None], default=0.0) or 1.0
        for mi, (m, v) in enumerate(zip(methods, vals)):
            y = y0 + 20 + mi * (bar_h + 4)
            dr.text((4, y + 2), m, fill="black", font=font)
            if v is None:
                dr.text((label_w, y + 2), "n/a", fill=(120, 120, 120), font=font)
                continue
            w = int(round(panel_w * abs(v) / top))
            dr.rectangle([label_w, y, label_w + max(w, 1), y + bar_h], fill=palette[mi % len(palette)])
            dr.text((label_w + w + 4, y + 2), f"{v:.{DECIMALS.get(k, 4)}f}", fill="black", font=font)
    with atomic_path(path) as tmp:
        img.save(tmp, format="PNG")


def write_results_table(results: Mapping[str, Mapping], out_dir, stem: str = "results",
                        keys: Sequence[str] = METRIC_KEYS) -> Dict[str, Path]:
    """Write ``<stem>.csv``, ``<stem>.md`` and ``<stem>.png`` for ``{method: {psnr, ssim, lpips, iou}}``.

    Missing / non-finite values are empty in the CSV, '—' in markdown and 'n/a' in the chart.
    Returns the three paths.
    """
    if not results:
        raise ValueError("write_results_table: no methods given")
    unknown = [k for k in keys if k not in HIGHER_IS_BETTER]
    if unknown:
        raise ValueError(f"write_results_table: unknown metric keys {unknown}; known {list(HIGHER_IS_BETTER)}")
    out = Path(out_dir)
    paths = {"csv": out / f"{stem}.csv", "md": out / f"{stem}.md", "png": out / f"{stem}.png"}
    with atomic_path(paths["csv"]) as tmp:
        with open(tmp, "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(["method", *keys])
            for method, r in results.items():
                w.writerow([method, *["" if _num(r.get(k)) is None else repr(_num(r.get(k))) for k in keys]])
    with atomic_path(paths["md"]) as tmp:
        tmp.write_text(markdown_table(results, keys))
    bar_chart(results, paths["png"], keys)
    return paths


def read_results_csv(path) -> Dict[str, Dict[str, Optional[float]]]:
    """Inverse of the CSV written by :func:`write_results_table`."""
    with open(path, newline="") as f:
        rows: List[Dict[str, str]] = list(csv.DictReader(f))
    if rows and "method" not in rows[0]:
        raise ValueError(f"{path}: not a moremouse results CSV (no 'method' column)")
    return {r["method"]: {k: (float(v) if v != "" else None) for k, v in r.items() if k != "method"} for r in rows}


def write_summary_json(path, metrics: Mapping, notes: Optional[Mapping] = None) -> Path:
    """Write ``{psnr, ssim, lpips, iou, lpips_status, ...reasons, notes}`` as strict JSON (plus
    ``count``, ``input_blind`` and ``input_controls`` when ``metrics`` has them).

    A metric that is missing or non-finite (e.g. PSNR of identical images) is written as null, with a
    ``<key>_reason``; LPIPS null always carries ``lpips_reason``.
    """
    out: Dict = {}
    for k in METRIC_KEYS:
        raw = metrics.get(k)
        v = _num(raw)
        out[k] = v
        if v is None:
            given = metrics.get(f"{k}_reason")
            out[f"{k}_reason"] = given or ("not measured" if raw is None else f"non-finite value {raw!r}")
    out["lpips_status"] = metrics.get("lpips_status", "unknown" if out["lpips"] is None else "unreported")
    for extra in ("count", "input_blind", "input_controls"):
        if extra in metrics:
            out[extra] = metrics[extra]
    out["notes"] = dict(notes or {})
    path = Path(path)
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(out, indent=2, allow_nan=False, default=str) + "\n")
    return path


__all__ = ["markdown_table", "bar_chart", "write_results_table", "read_results_csv", "write_summary_json"]
