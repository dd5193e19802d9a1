"""``moremouse-eval``: compare reconstruction methods on the held-out evaluation set (paper Table 1).

    moremouse-eval ckpt_path=RUN/checkpoints/last.ckpt            # MoReMouse vs. the references (configs/eval.yaml)
    moremouse-eval ckpt_path=A.ckpt +methods.ablation='{name: moremouse, ckpt_path: B.ckpt}'
    moremouse-eval data_root=/data/dense_view-xxxx ckpt_path=...   # an existing dataset folder

Writes results.csv, results.md, results.png (bar chart), qualitative.png, summary.json/.md into
``out`` (default: the Hydra run dir).
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any, Dict, Optional

from omegaconf import DictConfig

from ..errors import ConfigError, InputNotFoundError
from ..utils.config_checks import check_config
from ..utils.output_folders import lock_output_folder, refuse_nonempty, writable_folder
from ._hydra import hydra_entry, resolve_ckpt

log = logging.getLogger("moremouse.eval")
#: how the messages name the output folder
OUT_WHAT = "evaluation output folder (out=)"


def build_methods(cfg: DictConfig, specs: Optional[Dict[str, Any]] = None,
                  context: Optional[Dict[str, Any]] = None) -> Dict[str, Any]:
    """{label: {name: <baseline key>, ...args}} -> {label: ReconstructionMethod}.

    Default specs: the ``methods`` mapping plus the ``ckpt_path`` shorthand (``ckpt``: deprecated alias). Baselines that take the
    scene's ``body`` / ``pose_prior`` / ``generation`` / ``source`` / ``renderer`` (/ ``data_root``) get ``context``
    (default: the run's data config without a dataset folder, :func:`moremouse.baselines.scene_context`)."""
    from ..baselines import build_methods as build, scene_context
    from ..utils.config import plain_dict

    if specs is None:
        specs = plain_dict(cfg.get("methods"))
        ckpt = resolve_ckpt(cfg, required=False)
        if ckpt:  # main row: the estimated viewpoint; the true input camera is the ORACLE row
            view = str(cfg.get("viewpoint") or "estimate")
            main = {"name": "moremouse", "ckpt_path": ckpt, "viewpoint": view}
            if view == "estimate":
                main["pose_estimator"] = cfg.get("pose_estimator")
            given = {"moremouse_given_camera": {"name": "moremouse", "ckpt_path": ckpt, "viewpoint": "given",
                                                "label": "MoReMouse (ORACLE: true input camera)"}}
            specs = {"moremouse": main, **(given if view == "estimate" else {}), **specs}
        if not specs:
            raise ConfigError("nothing to evaluate: give ckpt_path=PATH and/or methods.<label>={name: <baseline key>, ...}")
    if context is None:
        context = scene_context(cfg.body, cfg.pose_prior, cfg.data.generation)
    return build(specs, context)


def run(cfg: DictConfig) -> Dict[str, Any]:
    check_config(cfg, ("data", "eval"))  # types and sizes before any work
    out, overwrite = Path(cfg.get("out") or cfg.paths.output_dir).expanduser(), bool(cfg.get("overwrite", False))
    refuse_nonempty(writable_folder(out, OUT_WHAT), overwrite, "evaluation output")  # before touching it
    # one evaluation at a time writes ``out``; the emptiness check again, under the lock
    with lock_output_folder(out, "moremouse-eval", OUT_WHAT):
        refuse_nonempty(out, overwrite, "evaluation output")
        return _evaluate(cfg, out)


def _evaluate(cfg: DictConfig, out: Path) -> Dict[str, Any]:
    import torch

    from ..baselines import scene_context
    from ..data.generate import ensure_dataset
    from ..data.shards import read_manifest
    from ..evaluation import EvalConfig, evaluate_methods, write_evaluation

    if cfg.get("data_root"):
        root = Path(cfg.data_root)
        if not (root / "manifest.json").is_file():
            raise InputNotFoundError(f"data_root {root} has no manifest.json (not a dense-view dataset)")
        manifest = read_manifest(root)  # the scene references render the dataset's own scene
        context = scene_context(manifest["body"], manifest["pose_prior"], manifest["generation"], root)
    else:
        root, _ = ensure_dataset(cfg.data, cfg.body, cfg.pose_prior, str(cfg.paths.data_dir))
        context = scene_context(cfg.body, cfg.pose_prior, cfg.data.generation, root)
    methods = build_methods(cfg, context=context)
    eval_cfg = EvalConfig.from_any(cfg.eval)
    with torch.no_grad():
        results = evaluate_methods(methods, str(root), eval_cfg, out_dir=out)
    main = next(iter(methods))
    paths = write_evaluation(results, out, main, {"data": str(root), "methods": ", ".join(methods)})
    print(paths["md"].read_text())
    sets = {"synthetic": results}
    real = run_real_set(cfg, methods, eval_cfg, out / "real", main)
    if real is not None:
        sets["real"] = real
    from ..evaluation.tables import method_status, status_markdown, write_paper_tables

    status = {k: v for k, v in method_status().items() if k not in {spec_name(m) for m in methods.values()}}
    print(status_markdown(status))
    paths.update(write_paper_tables(out, sets, status=status))
    print(f"wrote {', '.join(str(p) for p in paths.values())}")
    return results


def spec_name(method: Any) -> str:
    """The registry key a built method came from (its class's registered name), or ''."""
    from ..registry import REGISTRY

    for key in REGISTRY.keys("baseline"):
        if REGISTRY.find("baseline", key) is type(method):
            return key
    return ""


def run_real_set(cfg: DictConfig, methods: Dict[str, Any], eval_cfg: Any, out: Path, main: str) -> Optional[Dict]:
    """The real-data protocol (``real`` node) with the same methods; None when disabled or, with
    ``real.capture`` null, when the real assets are absent (one warning)."""
    import torch

    from ..evaluation import write_evaluation
    from ..evaluation.capture_eval import describe, evaluate_capture
    from ..evaluation.capture_set import CaptureEvalConfig, CaptureEvalSet

    rc = CaptureEvalConfig.from_any(cfg.get("real"))
    if not rc.enabled:
        return None
    scored = {n: m for n, m in methods.items() if not getattr(m, "needs_scene", False)}
    if len(scored) < len(methods):  # external_renders (renders of the export's scenes), retrieval_oracle (their truth)
        log.warning("real-data evaluation without %s (they need the synthetic set's scenes: renders made for its "
                    "export, or its ground truth)", ", ".join(sorted(set(methods) - set(scored))))
    if not scored:
        return None
    methods, main = scored, main if main in scored else next(iter(scored))
    capture = rc.capture
    if capture is None:
        try:
            capture = str(frame0_capture(cfg))
        except InputNotFoundError as exc:
            log.warning("real-data evaluation skipped: %s", exc)
            return None
    elif not Path(capture).is_dir():
        raise InputNotFoundError(f"real.capture {capture} is not a folder (a capture: docs/capture_format.md)")
    size = eval_cfg.input_size or [cfg.data.generation.resolution] * 2
    ds = CaptureEvalSet(capture, rc, eval_cfg.input_fraction, size, cfg.data.generation.source.get("background", "white"),
                        cfg.paths.get("assets_dir"))
    with torch.no_grad():
        res = evaluate_capture(methods, ds, eval_cfg.lpips_trunk, eval_cfg.allow_random_lpips_trunk, rc.controls,
                               eval_cfg.control_methods, out_dir=out, preview_items=rc.preview_items)
    write_evaluation(res, out, main, {**{k: str(v) for k, v in describe(ds).items()}, **rc.extra})
    print((out / "summary.md").read_text())
    return res


def frame0_capture(cfg: DictConfig) -> Path:
    """markerless_mouse_1 frame 0 as a capture in the user cache (imported once from the assets)."""
    from ..capture.real import import_frame0_real
    from ..evaluation.real_scene import resolve_assets

    assets = resolve_assets(cfg.paths.get("assets_dir"))
    return import_frame0_real(Path(cfg.paths.cache_dir) / "captures" / "markerless_mouse_1_frame0", assets)


#: console-script entry point (Hydra main over configs/eval.yaml)
main = hydra_entry("eval")(run)

if __name__ == "__main__":
    main()
