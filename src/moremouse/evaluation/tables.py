"""Paper-style tables over several evaluation sets: ours (measured) beside the paper's (cited).

``tables.md``: per set, our methods (PSNR / SSIM / LPIPS / IoU and, when measured, the embedding
scores) and then the comparable paper table (:data:`~.paper_numbers.COMPARABLE`), labelled as cited;
``tables.csv``: one row per (set, source, method) with ``source`` = ``measured`` or the paper table.
"""

from __future__ import annotations

import csv
from pathlib import Path
from typing import Any, Dict, Mapping, Sequence

from ..metrics.embedding import EMBEDDING_KEYS
from ..metrics.image import METRIC_KEYS
from ..metrics.report import _num, markdown_table, table_keys
from ..utils.paths import atomic_path
from .paper_numbers import COMPARABLE, PAPER_TABLES


def method_status() -> Dict[str, str]:
    """``{baseline key: status}`` of every registered method that reports one (a ``status()``
    classmethod: the upstream plug-ins' ``available`` / ``missing: ...``), without building any."""
    from ..registry import REGISTRY

    out = {}
    for key in REGISTRY.keys("baseline"):
        status = getattr(REGISTRY.find("baseline", key), "status", None)
        if callable(status):
            try:
                out[key] = str(status())
            except Exception as exc:  # a plug-in's status must not stop the tables
                out[key] = f"status failed: {type(exc).__name__}: {exc}"
    return out


def status_markdown(status: Mapping[str, str]) -> str:
    """The registered methods that were not evaluated here, with their status."""
    if not status:
        return ("## Upstream methods\n\nNone registered: `pip install ./plugins/moremouse-upstream` registers the "
                "paper's upstream methods (TripoSR, Triplane-GS, LGM, InstantMesh, 3D Fauna, TRELLIS).\n")
    lines = ["## Upstream methods (registered plug-ins, evaluated only when configured and available)", "",
             "| method | status |", "|---|---|"]
    lines += [f"| {k} | {v} |" for k, v in sorted(status.items())]
    return "\n".join(lines) + "\n"


def paper_tables_markdown(sets: Mapping[str, Mapping[str, Mapping[str, Any]]],
                          notes: Mapping[str, str] = None, status: Mapping[str, str] = None) -> str:
    """Markdown for ``{set name: {method: summary}}`` (module docstring) and the methods' ``status``."""
    lines = ["# Evaluation tables", ""]
    for name, results in sets.items():
        rows = {f"{m} ({r.get('label', m)})" if r.get("label") and r.get("label") != m else m: r
                for m, r in results.items()}
        lines += [f"## {name}: measured here", ""]
        if notes and notes.get(name):
            lines += [notes[name], ""]
        lines += [markdown_table(rows, table_keys(results)), ""]
        ref = COMPARABLE.get(name)
        if ref:
            t = PAPER_TABLES[ref]
            lines += [f"### {t['caption']} — cited from the paper ({t['source']}), not measured here", "",
                      markdown_table(t["rows"], METRIC_KEYS), ""]
    if status is not None:
        lines += [status_markdown(status)]
    return "\n".join(lines) + "\n"


def write_paper_tables(out_dir: Path, sets: Mapping[str, Mapping[str, Mapping[str, Any]]],
                       notes: Mapping[str, str] = None, status: Mapping[str, str] = None) -> Dict[str, Path]:
    """Write ``tables.md`` and ``tables.csv`` into ``out_dir``; returns their paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = {"tables_md": out / "tables.md", "tables_csv": out / "tables.csv"}
    with atomic_path(paths["tables_md"]) as tmp:
        tmp.write_text(paper_tables_markdown(sets, notes, status))
    keys = tuple(METRIC_KEYS) + tuple(EMBEDDING_KEYS)
    with atomic_path(paths["tables_csv"]) as tmp:
        with open(tmp, "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(["set", "source", "method", *keys])
            for name, results in sets.items():
                for m, r in results.items():
                    w.writerow([name, "measured", m, *["" if _num(r.get(k)) is None else repr(_num(r.get(k)))
                                                       for k in keys]])
                ref = COMPARABLE.get(name)
                for m, r in (PAPER_TABLES[ref]["rows"].items() if ref else ()):
                    w.writerow([name, f"paper {PAPER_TABLES[ref]['source']}", m,
                                *["" if r.get(k) is None else repr(float(r[k])) for k in keys]])
    return paths


__all__ = ["method_status", "status_markdown", "paper_tables_markdown", "write_paper_tables"]
