"""Evaluate methods as in the paper: one input view per held-out frame, the other orthogonal
views synthesised; PSNR / SSIM / LPIPS against the rendered ground truth and IoU of the predicted
masks against the visual hull carved from all ground-truth masks of that frame. Methods that read
their image are also scored with blank and shuffled inputs (input controls, :mod:`.controls`)."""

from __future__ import annotations

import json
import logging
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Dict, List, Mapping, Optional, Tuple

import torch
from torch import Tensor
from tqdm import tqdm

from ..cameras import Cameras
from ..data.dataset import DenseViewDataset, cameras_from_sample
from ..errors import ConfigError
from ..perceptual import lpips_or_reason
from ..data.targets import resize_targets
from ..metrics.report import table_keys
from ..metrics import (MetricSuite, carve_visual_hull, paired_comparisons, paired_markdown, render_hull_masks,
                       write_per_view_csv, write_results_table, write_summary_json)
from ..utils.images import save_png, tile_grid
from .embedding_scores import EmbeddingSuite, LazyEmbeddingScorer
from .control_report import controls_markdown, flagged_methods, summarize_controls
from .controls import CONTROLS, ControlInput, control_inputs, uses_image

log = logging.getLogger(__name__)


@dataclass
class EvalConfig:
    """Knobs of :func:`evaluate_methods` (``eval`` node of the train / eval configs)."""

    max_scenes: Optional[int] = None  # None = every evaluation frame
    hull_resolution: int = 96  # voxels per side of the visual-hull grid in [-1, 1]^3
    hull_step: float = 0.5  # ray-march step in voxels
    input_fraction: float = 0.75
    # [H, W] of the preprocessed input, as in training (data.sample.input_size); None = rendered size
    input_size: Optional[Any] = None
    seed: int = 0  # which view is the input (deterministic per scene)
    lpips_trunk: Optional[str] = None
    allow_random_lpips_trunk: bool = False
    preview_scenes: int = 4
    # square side at which methods render and are scored; None = the stored views' size. Ground
    # truth is area-averaged to it (as the training targets), the hull masks are rendered at it.
    resolution: Optional[int] = None
    # input controls: also score every method that reads its image (``uses_image``) with a blank
    # and a shuffled input (:mod:`.controls`) and flag it input-blind when it does not beat them
    controls: bool = True
    # methods that get the controls (None = every method that reads its image)
    control_methods: Optional[List[str]] = None
    # embedding scores (:mod:`moremouse.metrics.embedding`) of methods that render an embedding:
    # PSNR inside the ground-truth mask and the correspondence error in mm
    embedding_scores: bool = True

    def __post_init__(self) -> None:  # zero sizes gave singular matrices deep inside the evaluation
        from ..utils.config_checks import check_config

        check_config({"eval": dict(self.__dict__)}, ("eval",))

    @classmethod
    def from_any(cls, cfg: Any) -> "EvalConfig":
        from ..utils.config import plain_dict

        d = plain_dict(cfg)
        unknown = set(d) - set(cls.__dataclass_fields__)
        if unknown:
            raise ConfigError(f"eval config: unknown keys {sorted(unknown)}; known {sorted(cls.__dataclass_fields__)}")
        return cls(**d)


def _scene_views(ds: DenseViewDataset, sample: Mapping[str, Any], cfg: EvalConfig) -> Tuple[Cameras, Tensor, Tensor]:
    """A sample's target cameras, ground-truth RGB (at ``cfg.resolution``) and visual-hull masks."""
    cams = target_cameras(sample, cfg)
    target_rgb = sample["target_rgb"]
    if cfg.resolution is not None:
        target_rgb = resize_targets({"target_rgb": target_rgb[None], "target_mask": sample["target_mask"][None]},
                                    int(cfg.resolution))["rgb"][0]
    scene = int(sample["scene"])
    all_cams = Cameras.from_dict(ds.reader.meta(scene)["cameras"])
    all_masks = torch.from_numpy(ds.reader.views(scene, list(range(ds.num_views)), ["mask"])["mask"]).float()
    hull = carve_visual_hull(all_masks, all_cams, (-1.0, -1.0, -1.0), (1.0, 1.0, 1.0), resolution=cfg.hull_resolution)
    return cams, target_rgb, render_hull_masks(hull, cams, step=cfg.hull_step)


def _embedding_scores(lazy: LazyEmbeddingScorer, sample: Mapping[str, Any], cams: Cameras,
                      pred: Optional[Mapping[str, Tensor]],
                      cfg: EvalConfig) -> Optional[Dict[str, Tensor]]:
    """Embedding scores of one prediction (None when the method renders no embedding); ``pred``
    None scores the ground-truth embedding image itself (the floor of the measure)."""
    if (pred is not None and "embedding" not in pred) or "target_embedding" not in sample:
        return None
    scorer = lazy.get()
    if scorer is None:
        return None
    t = resize_targets({"target_embedding": sample["target_embedding"][None], "target_mask": sample["target_mask"][None]},
                       cams.height)
    emb = t["embedding"][0] if pred is None else pred["embedding"]
    return scorer.score(int(sample["frame"]), cams, emb, t["embedding"][0], t["mask"][0])


def _real_input(sample: Mapping[str, Any]) -> ControlInput:
    camera = cameras_from_sample(sample, "input", preprocessed=True)
    return ControlInput(sample["input_rgb"], sample["input_mask"], camera, int(sample["scene"]))


def target_cameras(sample: Mapping[str, Any], cfg: EvalConfig) -> Cameras:
    """The V cameras a sample's methods render (at ``cfg.resolution`` when set)."""
    cams = cameras_from_sample(sample, "target")
    return cams if cfg.resolution is None else cams.resized(int(cfg.resolution), int(cfg.resolution))


def eval_dataset(data_root: str, cfg: EvalConfig) -> Tuple[DenseViewDataset, int]:
    """The evaluation split as every method sees it (each scene's input view drawn from ``cfg.seed``,
    inputs preprocessed with ``cfg.input_fraction`` / ``cfg.input_size``) and the number of scenes
    evaluated (``cfg.max_scenes``); :mod:`.export` writes the same inputs for external methods."""
    ds = DenseViewDataset(data_root, "eval", num_target_views=None, deterministic=True,
                          seed=cfg.seed, input_fraction=cfg.input_fraction,
                          input_size=cfg.input_size)
    n = len(ds) if cfg.max_scenes is None else min(len(ds), int(cfg.max_scenes))
    if n < 1:  # empty tables with exit status 0 would read as a result
        raise ConfigError(f"nothing to evaluate: eval.max_scenes={cfg.max_scenes!r} and the eval split of {data_root} "
                          f"has {len(ds)} scene(s); give eval.max_scenes >= 1 (or null for all)")
    return ds, n


#: why a method without ``supports_controls`` (renders made elsewhere) has no input controls
CONTROLS_NOT_AVAILABLE = "controls not available (renders made elsewhere from the real inputs only)"


def controls_available(method: Any) -> bool:
    """Whether the blank / shuffled input controls can be run for ``method`` (``supports_controls``)."""
    return bool(getattr(method, "supports_controls", True))


def predict_kwargs(method: Any, sample: Mapping[str, Any]) -> Dict[str, Any]:
    """``scene`` (dataset scene index) and ``target_views`` for methods with ``needs_scene``, else {}."""
    if not getattr(method, "needs_scene", False):
        return {}
    return {"scene": int(sample["scene"]), "target_views": [int(v) for v in sample["target_views"]]}


def evaluate_methods(methods: Mapping[str, Any], data_root: str, cfg: EvalConfig, out_dir: Optional[Path] = None,
                     progress: bool = True) -> Dict[str, Dict[str, Any]]:
    """Run every method on the evaluation split of the dense-view dataset at ``data_root``.

    Returns ``{method: summary}`` with ``psnr, ssim, lpips, iou`` (+ ``lpips_status``, reasons,
    ``count``, ``seconds_per_frame``, ``per_view``: ``{views: [(scene, view)], <metric>: list}``,
    the same views in the same order for every method). With ``cfg.controls`` every method that
    reads its image (:func:`uses_image`) also has ``controls``: ``{"blank" | "shuffled": summary
    with per_view}``, the same views scored with the control inputs of :mod:`.controls`. Writes a
    qualitative grid to ``out_dir/qualitative.png``.
    """
    ds, n = eval_dataset(data_root, cfg)
    handle, lpips_status = lpips_or_reason(cfg.lpips_trunk, cfg.allow_random_lpips_trunk)
    if handle is None:
        log.warning("LPIPS not computed: %s", lpips_status)
    controlled = [name for name, m in methods.items() if cfg.controls and uses_image(m) and controls_available(m)
                  and (cfg.control_methods is None or name in cfg.control_methods)]
    if controlled and n < 2:
        log.warning("input controls: %d evaluated scene(s); the shuffled control is the scene's own input", n)
    runs = [(name, None) for name in methods] + [(name, c) for name in controlled for c in CONTROLS]
    suites = {run: MetricSuite(handle, lpips_reason=lpips_status) for run in runs}
    scorer = LazyEmbeddingScorer(data_root) if cfg.embedding_scores else None
    emb_suites = {name: EmbeddingSuite() for name in methods} if scorer is not None else {}
    floor = EmbeddingSuite()
    seconds = {name: 0.0 for name in methods}
    preview_rows, views = [], []
    for i in tqdm(range(n), desc="evaluate", disable=not progress):
        sample = ds[i]
        cams, target_rgb, hull_masks = _scene_views(ds, sample, cfg)
        views += [(int(sample["scene"]), int(v)) for v in sample["target_views"]]
        inputs = {None: _real_input(sample), **(control_inputs(ds, sample, i, n) if controlled else {})}
        row = [sample["input_rgb"]]
        for name, control in runs:
            inp = inputs[control]
            t0 = time.perf_counter()
            pred = methods[name].predict(inp.rgb, inp.mask, cams, input_camera=inp.camera,
                                         **predict_kwargs(methods[name], sample))
            suites[(name, control)].update(pred["rgb"].float(), target_rgb, pred["mask"].float(), hull_masks)
            if control is None:
                seconds[name] += time.perf_counter() - t0
                row += list(pred["rgb"]) if i < cfg.preview_scenes else []
                if scorer is not None:
                    emb_suites[name].update(_embedding_scores(scorer, sample, cams, pred, cfg), len(cams))
        if scorer is not None and scorer.built:  # the measure's floor: the ground-truth embedding image itself
            floor.update(_embedding_scores(scorer, sample, cams, None, cfg), len(cams))
        if i < cfg.preview_scenes:
            preview_rows.append(row + list(target_rgb))
    results: Dict[str, Dict[str, Any]] = {}
    for (name, control), suite in suites.items():
        s = suite.summary()
        s["per_view"] = {"views": views, **{k: list(v) for k, v in suite.values.items()}}
        if control is None and name in emb_suites and any(v == v for v in emb_suites[name].values["corr_mm"]):
            s.update(emb_suites[name].summary())
            s["corr_mm_floor"] = floor.summary()["corr_mm"]
            s["per_view"].update(emb_suites[name].values)
        if control is None:
            s["seconds_per_frame"] = seconds[name] / max(n, 1)
            s["label"] = getattr(methods[name], "label", name)
            if cfg.controls and uses_image(methods[name]) and not controls_available(methods[name]):
                s["input_controls_status"] = CONTROLS_NOT_AVAILABLE
            results[name] = s
        else:
            results[name].setdefault("controls", {})[control] = s
    if out_dir is not None and preview_rows:
        save_png(Path(out_dir) / "qualitative.png", tile_grid(preview_rows))
    return results


def _split_results(results: Mapping[str, Mapping[str, Any]]):
    """-> (per-view lists per method and per ``method@control``, results without per-view lists,
    with ``input_controls`` / ``input_blind`` for the methods scored with controls)."""
    per_view = {name: r["per_view"] for name, r in results.items() if r.get("per_view")}
    out = {}
    for name, r in results.items():
        out[name] = {k: v for k, v in r.items() if k not in ("per_view", "controls")}
        if r.get("controls") and name in per_view:
            ctrl = summarize_controls(per_view[name], r["controls"])
            out[name]["input_controls"] = ctrl
            out[name]["input_blind"] = {c: v["input_blind"] for c, v in ctrl.items()}
    controls_pv = {f"{name}@{c}": s["per_view"] for name, r in results.items() if name in per_view
                   for c, s in (r.get("controls") or {}).items()}
    return per_view, controls_pv, out


def write_evaluation(results: Mapping[str, Mapping[str, Any]], out_dir: Path, main_method: str,
                     notes: Optional[Mapping[str, Any]] = None) -> Dict[str, Path]:
    """``summary.json`` (main method: psnr, ssim, lpips, iou, and its input controls), ``results.{csv,md,png}``
    (all methods), ``summary.md`` (the markdown table, the input controls with the input-blind flags,
    the paired per-view comparison of the main method with every other one, and notes),
    ``per_view.csv`` (methods and ``method@control`` runs) and ``all_methods.json`` (with the
    comparisons, ``input_controls`` and ``input_blind``)."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    per_view, controls_pv, results = _split_results(results)
    main = results[main_method]
    note = dict(notes or {})
    note.setdefault("lpips_status", main.get("lpips_status"))
    note.setdefault("views", main.get("count"))
    floors = [r["corr_mm_floor"] for r in results.values() if r.get("corr_mm_floor") is not None]
    if floors:
        note.setdefault("corr_mm floor (the ground-truth embedding image scored as a prediction)", f"{floors[0]:.2f} mm")
    blind = flagged_methods(results)
    for name, controls in blind.items():
        log.warning("INPUT-BLIND: %s does not beat its %s-input control(s) (see summary.md)", name, ", ".join(controls))
    if blind:
        note.setdefault("input_blind", "; ".join(f"{n}: {', '.join(c)}" for n, c in blind.items()))
    paths = {"summary": write_summary_json(out_dir / "summary.json", main, note)}
    keys = table_keys(results)
    paths.update(write_results_table(results, out_dir, stem="results", keys=keys))
    lines = [f"# Evaluation ({main.get('count')} views)", "", paths["md"].read_text(), ""]
    lines += controls_markdown(results)
    lines += [f"- {name}: {r['input_controls_status']}" for name, r in results.items() if r.get("input_controls_status")]
    if main_method in per_view:
        views = per_view[main_method]["views"]
        if any(p["views"] != views for p in [*per_view.values(), *controls_pv.values()]):
            raise ValueError("write_evaluation: methods were scored on different views; cannot pair them")
        paths["per_view"] = write_per_view_csv(out_dir / "per_view.csv", views, {**per_view, **controls_pv}, keys)
    if main_method in per_view and len(per_view) > 1:
        paired = paired_comparisons(per_view, main_method, keys)
        for name, comp in paired.items():
            results[name]["paired_vs_" + main_method] = comp
        lines += [f"Paired over the {len(views)} views ({main_method} minus the other method; 95% CI over the "
                  f"{len({v[0] for v in views})} frames; wins = views where {main_method} is better):", "",
                  paired_markdown(paired, main_method, keys), ""]
    for k, v in note.items():
        lines.append(f"- {k}: {v}")
    from ..utils.paths import atomic_path

    with atomic_path(out_dir / "summary.md") as tmp:
        tmp.write_text("\n".join(lines) + "\n")
    with atomic_path(out_dir / "all_methods.json") as tmp:
        tmp.write_text(json.dumps(results, indent=1, default=str))
    paths["summary_md"] = out_dir / "summary.md"
    return paths
