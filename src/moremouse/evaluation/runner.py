"""Evaluate methods as in the paper: one input view per held-out frame, the other orthogonal
views synthesised; PSNR / SSIM / LPIPS against the rendered ground truth and IoU of the predicted
masks against the visual hull carved from all ground-truth masks of that frame."""

from __future__ import annotations

import json
import logging
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Dict, Mapping, Optional

import torch
from tqdm import tqdm

from ..cameras import Cameras
from ..data.dataset import DenseViewDataset, cameras_from_sample
from ..losses import lpips_or_reason
from ..systems.targets import resize_targets
from ..metrics import (MetricSuite, carve_visual_hull, paired_comparisons, paired_markdown, render_hull_masks,
                       write_per_view_csv, write_results_table, write_summary_json)
from ..utils.images import save_png, tile_grid

log = logging.getLogger(__name__)


@dataclass
class EvalConfig:
    """Knobs of :func:`evaluate_methods` (``eval`` node of the train / eval configs)."""

    max_scenes: Optional[int] = None  # None = every evaluation frame
    hull_resolution: int = 96  # voxels per side of the visual-hull grid in [-1, 1]^3
    hull_step: float = 0.5  # ray-march step in voxels
    input_fraction: float = 0.75
    seed: int = 0  # which view is the input (deterministic per scene)
    lpips_trunk: Optional[str] = None
    allow_random_lpips_trunk: bool = False
    preview_scenes: int = 4
    # square side at which methods render and are scored; None = the stored views' size. Ground
    # truth is area-averaged to it (as the training targets), the hull masks are rendered at it.
    resolution: Optional[int] = None

    @classmethod
    def from_any(cls, cfg: Any) -> "EvalConfig":
        from ..utils.config import plain_dict

        d = plain_dict(cfg)
        unknown = set(d) - set(cls.__dataclass_fields__)
        if unknown:
            raise ValueError(f"eval config: unknown keys {sorted(unknown)}; known {sorted(cls.__dataclass_fields__)}")
        return cls(**d)


def evaluate_methods(methods: Mapping[str, Any], data_root: str, cfg: EvalConfig, out_dir: Optional[Path] = None,
                     progress: bool = True) -> Dict[str, Dict[str, Any]]:
    """Run every method on the evaluation split of the dense-view dataset at ``data_root``.

    Returns ``{method: summary}`` with ``psnr, ssim, lpips, iou`` (+ ``lpips_status``, reasons,
    ``count``, ``seconds_per_frame``, ``per_view``: ``{views: [(scene, view)], <metric>: list}``,
    the same views in the same order for every method). Writes a qualitative grid to
    ``out_dir/qualitative.png``.
    """
    ds = DenseViewDataset(data_root, "eval", num_target_views=None, deterministic=True,
                          seed=cfg.seed, input_fraction=cfg.input_fraction)
    n = len(ds) if cfg.max_scenes is None else min(len(ds), int(cfg.max_scenes))
    handle, lpips_status = lpips_or_reason(cfg.lpips_trunk, cfg.allow_random_lpips_trunk)
    if handle is None:
        log.warning("LPIPS not computed: %s", lpips_status)
    suites = {name: MetricSuite(handle, lpips_reason=lpips_status) for name in methods}
    seconds = {name: 0.0 for name in methods}
    preview_rows, views = [], []
    for i in tqdm(range(n), desc="evaluate", disable=not progress):
        sample = ds[i]
        cams = cameras_from_sample(sample, "target")
        target_rgb = sample["target_rgb"]
        if cfg.resolution is not None:
            cams = cams.resized(int(cfg.resolution), int(cfg.resolution))
            target_rgb = resize_targets({"target_rgb": target_rgb[None], "target_mask": sample["target_mask"][None]},
                                        int(cfg.resolution))["rgb"][0]
        in_cam = cameras_from_sample(sample, "input", preprocessed=True)
        scene = int(sample["scene"])
        views += [(scene, int(v)) for v in sample["target_views"]]
        meta = ds.reader.meta(scene)
        all_cams = Cameras.from_dict(meta["cameras"])
        all_masks = torch.from_numpy(ds.reader.views(scene, list(range(ds.num_views)), ["mask"])["mask"]).float()
        hull = carve_visual_hull(all_masks, all_cams, (-1.0, -1.0, -1.0), (1.0, 1.0, 1.0),
                                 resolution=cfg.hull_resolution)
        hull_masks = render_hull_masks(hull, cams, step=cfg.hull_step)
        row = [sample["input_rgb"]]
        for name, method in methods.items():
            t0 = time.perf_counter()
            pred = method.predict(sample["input_rgb"], sample["input_mask"], cams, input_camera=in_cam)
            seconds[name] += time.perf_counter() - t0
            suites[name].update(pred["rgb"].float(), target_rgb, pred["mask"].float(), hull_masks)
            if i < cfg.preview_scenes:
                row += list(pred["rgb"])
        if i < cfg.preview_scenes:
            preview_rows.append(row + list(target_rgb))
    results = {}
    for name, suite in suites.items():
        s = suite.summary()
        s["seconds_per_frame"] = seconds[name] / max(n, 1)
        s["label"] = getattr(methods[name], "label", name)
        s["per_view"] = {"views": views, **{k: list(v) for k, v in suite.values.items()}}
        results[name] = s
    if out_dir is not None and preview_rows:
        save_png(Path(out_dir) / "qualitative.png", tile_grid(preview_rows))
    return results


def write_evaluation(results: Mapping[str, Mapping[str, Any]], out_dir: Path, main_method: str,
                     notes: Optional[Mapping[str, Any]] = None) -> Dict[str, Path]:
    """``summary.json`` (main method: psnr, ssim, lpips, iou), ``results.{csv,md,png}`` (all methods),
    ``summary.md`` (the markdown table, the paired per-view comparison of the main method with
    every other one, and notes), ``per_view.csv`` and ``all_methods.json`` (with the comparisons)."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    per_view = {name: r["per_view"] for name, r in results.items() if r.get("per_view")}
    results = {name: {k: v for k, v in r.items() if k != "per_view"} for name, r in results.items()}
    main = results[main_method]
    note = dict(notes or {})
    note.setdefault("lpips_status", main.get("lpips_status"))
    note.setdefault("views", main.get("count"))
    paths = {"summary": write_summary_json(out_dir / "summary.json", main, note)}
    paths.update(write_results_table(results, out_dir, stem="results"))
    md = paths["md"].read_text()
    lines = [f"# Evaluation ({main.get('count')} views)", "", md, ""]
    if main_method in per_view and len(per_view) > 1:
        views = per_view[main_method]["views"]
        if any(p["views"] != views for p in per_view.values()):
            raise ValueError("write_evaluation: methods were scored on different views; cannot pair them")
        paired = paired_comparisons(per_view, main_method)
        for name, comp in paired.items():
            results[name]["paired_vs_" + main_method] = comp
        paths["per_view"] = write_per_view_csv(out_dir / "per_view.csv", views, per_view)
        lines += [f"Paired over the {len(views)} views ({main_method} minus the other method; 95% CI over the "
                  f"{len({v[0] for v in views})} frames; wins = views where {main_method} is better):", "",
                  paired_markdown(paired, main_method), ""]
    for k, v in note.items():
        lines.append(f"- {k}: {v}")
    from ..utils.paths import atomic_path

    with atomic_path(out_dir / "summary.md") as tmp:
        tmp.write_text("\n".join(lines) + "\n")
    with atomic_path(out_dir / "all_methods.json") as tmp:
        tmp.write_text(json.dumps(results, indent=1, default=str))
    paths["summary_md"] = out_dir / "summary.md"
    return paths
