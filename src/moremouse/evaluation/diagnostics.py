"""Does a MoReMouse checkpoint use its input image? Diagnostics for before / after comparisons.

    python -m moremouse.evaluation.diagnostics RUN_DIR_OR_CKPT [--data-root DIR] [--scenes N]
        [--out FILE.json] [--curve] [--curve-scenes M] [--resolution R] [--probe-samples K]

Measurements (CPU, deterministic; see :mod:`.diagnostics_inputs` and :mod:`.diagnostics_model`):

1. ``input_dependence``: N evenly spaced held-out scenes predicted from the real input, a blank
   input and a far-away scene's input (same view index); PSNR, mask IoU, paired real − control
   differences with 95% intervals over scenes, relative triplane change.
2. ``pose_variation``: IoU between the predicted masks of two scenes vs between their ground truth.
3. ``embedding``: PSNR of the predicted embedding inside the ground-truth mask, real vs blank.
4. ``gradients``: gradient / weight norm per module on one training batch (the checkpoint's loss).
5. ``cross_attention``: per decoder block, output / residual norm and real-vs-blank change.
6. ``viewpoint_probe``: ridge probe from the encoder's pooled token to the input viewpoint.
7. ``curve`` (``--curve``): measurement 1's gaps for every checkpoint of the run against the step.

The data root defaults to the dense-view dataset the run trained on (its ``config.yaml``), else
the single ``dense_view-*`` folder of the user cache. The JSON summary is the last line printed.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import sys
import time
from pathlib import Path
from typing import Any, Dict, List, Optional, Sequence, Tuple

import torch

from ..utils.paths import atomic_path, cache_dir
from .controls import blank_input
from .diagnostics_curve import list_checkpoints, training_curve
from .diagnostics_inputs import (collect_predictions, embedding_fidelity, evenly_spaced, input_dependence,
                                 make_dataset, pose_variation, real_input)
from .diagnostics_model import cross_attention_stats, gradient_norms, viewpoint_probe

log = logging.getLogger("moremouse.diagnostics")

#: data settings used when the run folder records none (DenseViewDataset's defaults)
DEFAULT_SETTINGS = {"input_fraction": 0.75, "input_size": None, "seed": 0, "num_target_views": 1, "batch_size": 2}


# -- where things are ------------------------------------------------------------------------------

def resolve_checkpoint(target: str) -> Tuple[Path, Optional[Path]]:
    """(checkpoint, run folder or None) of a run folder (its ``checkpoints/last.ckpt``, else the
    checkpoint with the highest step) or a checkpoint file (run folder = the folder above
    ``checkpoints/``)."""
    p = Path(target).expanduser()
    if p.is_file():
        return p, (p.parent.parent if p.parent.name == "checkpoints" else None)
    if not p.is_dir():
        raise FileNotFoundError(f"{target}: neither a run folder nor a checkpoint file")
    ckpt_dir = p / "checkpoints" if (p / "checkpoints").is_dir() else p
    run_dir = p if ckpt_dir != p else (p.parent if p.name == "checkpoints" else None)
    if (ckpt_dir / "last.ckpt").is_file():
        return ckpt_dir / "last.ckpt", run_dir
    found = list_checkpoints(ckpt_dir)
    if not found:
        raise FileNotFoundError(f"{target}: no *.ckpt in {ckpt_dir}")
    return found[-1][1], run_dir


def run_config(run_dir: Optional[Path]):
    """The run's composed config (``config.yaml``, else ``.hydra/config.yaml``), or None."""
    from ..utils.files import read_yaml

    for cand in ([run_dir / "config.yaml", run_dir / ".hydra" / "config.yaml"] if run_dir else []):
        if cand.is_file():
            return read_yaml(cand, "training run config")
    return None


def _select(cfg, key: str, default: Any = None) -> Any:
    """``cfg.key`` resolved to plain Python (``default`` when absent or unresolvable)."""
    from omegaconf import OmegaConf

    if cfg is None:
        return default
    try:
        value = OmegaConf.select(cfg, key, default=default, throw_on_missing=False)
    except Exception:  # an interpolation that needs Hydra's runtime (e.g. ${hydra:...})
        return default
    return OmegaConf.to_container(value, resolve=True) if OmegaConf.is_config(value) else value


def data_settings(cfg) -> Dict[str, Any]:
    """Input preprocessing, view-choice seed and training-batch shape the run used (``data.sample``,
    ``data.loader``, ``eval.seed``), defaults where the config records none."""
    s = dict(DEFAULT_SETTINGS)
    sample, loader = _select(cfg, "data.sample", {}) or {}, _select(cfg, "data.loader", {}) or {}
    for key in ("input_fraction", "input_size", "num_target_views"):
        if key in sample:
            s[key] = sample[key]
    s["seed"] = int(_select(cfg, "eval.seed", sample.get("seed", 0)) or 0)
    s["batch_size"] = int(loader.get("batch_size", s["batch_size"]))
    s["source"] = "run config" if cfg is not None else "defaults (no config.yaml in the run folder)"
    return s


def resolve_data_root(explicit: Optional[str], cfg=None) -> Path:
    """The dense-view dataset: ``explicit``, else the run config's ``data.root`` or hashed
    ``<paths.data_dir>/dense_view-<hash>``, else the single ``dense_view-*`` folder in the user
    cache's ``data/``. Raises FileNotFoundError / ValueError (ambiguous) with the candidates."""
    if explicit:
        root = Path(explicit).expanduser()
        if not (root / "manifest.json").is_file():
            raise FileNotFoundError(f"--data-root {root}: no manifest.json (not a dense-view dataset)")
        return root
    for cand in _config_roots(cfg):
        if (cand / "manifest.json").is_file():
            return cand
    data = cache_dir("data")
    found = sorted(p for p in data.glob("dense_view-*") if (p / "manifest.json").is_file())
    if len(found) == 1:
        return found[0]
    if not found:
        raise FileNotFoundError(f"no dense-view dataset found: the run folder does not record one and {data} "
                                "holds no dense_view-*; pass --data-root DIR")
    raise ValueError(f"ambiguous data root: the run folder does not record its dataset and {data} holds "
                     f"{len(found)} ({', '.join(p.name for p in found)}); pass --data-root DIR")


def _config_roots(cfg) -> List[Path]:
    if cfg is None:
        return []
    out = [Path(str(_select(cfg, "data.root")))] if _select(cfg, "data.root") else []
    gen, body, prior = (_select(cfg, k) for k in ("data.generation", "body", "pose_prior"))
    if gen and body and prior:
        from ..data.generate import dataset_root

        out.append(dataset_root(str(_select(cfg, "paths.data_dir") or cache_dir("data")), gen, body, prior))
    return out


# -- measurements ----------------------------------------------------------------------------------

def _timed(seconds: Dict[str, float], name: str, fn, *args, **kw):
    t0 = time.perf_counter()
    out = fn(*args, **kw)
    seconds[name] = round(time.perf_counter() - t0, 3)
    log.info("%s: %.1f s", name, seconds[name])
    return out


def model_info(net, ckpt: Dict[str, Any]) -> Dict[str, Any]:
    """Reconstruction frame, lift, input-camera option, embedding channels, parameters, step."""
    return {"frame": getattr(net, "frame", "world"), "lift": getattr(net, "lift", "none"),
            "input_camera": getattr(net, "input_camera", "none"), "embedding_channels": int(net.embedding_channels),
            "parameters": int(net.num_parameters()["total"]), "global_step": ckpt.get("global_step")}


def run_diagnostics(ckpt_path: Path, data_root: Path, settings: Dict[str, Any], scenes: Optional[int] = 8,
                    resolution: Optional[int] = None, probe_samples: int = 200) -> Dict[str, Any]:
    """Measurements 1–6 on one checkpoint (see the module docstring) -> the summary dict."""
    from ..baselines.moremouse_method import load_network
    from ..utils.checkpoint import load_training_checkpoint

    ckpt = load_training_checkpoint(ckpt_path)
    net = load_network(str(ckpt_path))
    eval_ds, train_ds = make_dataset(data_root, "eval", settings), make_dataset(data_root, "train", settings)
    indices = evenly_spaced(len(eval_ds), scenes)
    sec: Dict[str, float] = {}
    results = _timed(sec, "predictions", collect_predictions, net, eval_ds, indices, resolution)
    samples = [eval_ds[k] for k in indices]
    pairs = [{"real": real_input(s), "blank": blank_input(s, eval_ds.background)} for s in samples]
    out = {"checkpoint": str(ckpt_path), "data_root": str(data_root), "settings": settings,
           "model": model_info(net, ckpt), "scenes": [r.scene for r in results], "resolution": resolution,
           "input_dependence": input_dependence(results), "pose_variation": pose_variation(results),
           "embedding": embedding_fidelity(results, net),
           "cross_attention": _timed(sec, "cross_attention", cross_attention_stats, net, pairs),
           "gradients": _timed(sec, "gradients", gradient_norms, ckpt, train_ds, settings["batch_size"]),
           "viewpoint_probe": _timed(sec, "viewpoint_probe", viewpoint_probe, net, train_ds, eval_ds,
                                     probe_samples, probe_samples)}
    dep = out["input_dependence"]
    out["flags"] = {"blank_interval_above_zero": dep["blank"]["interval_above_zero"],
                    "shuffled_interval_above_zero": dep["shuffled"]["interval_above_zero"],
                    "pose_variation_within_tolerance": out["pose_variation"]["within_tolerance"]}
    out["seconds"] = sec
    return out


# -- command line ----------------------------------------------------------------------------------

def to_json(x: Any) -> Any:
    """Plain JSON values: tensors / tuples -> lists, non-finite floats -> None, paths -> str."""
    if isinstance(x, dict):
        return {str(k): to_json(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [to_json(v) for v in x]
    if torch.is_tensor(x):
        return to_json(x.tolist())
    if isinstance(x, bool) or x is None or isinstance(x, (int, str)):
        return x
    if isinstance(x, float):
        return x if math.isfinite(x) else None
    if isinstance(x, Path):
        return str(x)
    try:
        return to_json(x.item())  # numpy scalars
    except AttributeError:
        return str(x)


def parse_args(argv: Optional[Sequence[str]] = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="python -m moremouse.evaluation.diagnostics",
                                description="Measure whether and how a MoReMouse checkpoint uses its input image.")
    p.add_argument("target", metavar="RUN_DIR_OR_CKPT", help="run folder (uses checkpoints/last.ckpt) or a checkpoint")
    p.add_argument("--data-root", help="dense-view dataset (default: the run's, else the single one in the cache)")
    p.add_argument("--scenes", type=int, default=8, help="held-out scenes, evenly spaced (default 8)")
    p.add_argument("--out", help="also write the JSON summary here")
    p.add_argument("--curve", action="store_true", help="blank / shuffled gaps of every checkpoint of the run")
    p.add_argument("--curve-scenes", type=int, default=4, help="held-out scenes per checkpoint of --curve (default 4)")
    p.add_argument("--resolution", type=int, help="render and score at this square side (default: stored size)")
    p.add_argument("--probe-samples", type=int, default=200, help="train / held-out inputs of the viewpoint probe")
    return p.parse_args(argv)


def main(argv: Optional[Sequence[str]] = None) -> int:
    args = parse_args(argv)
    logging.basicConfig(level=logging.INFO, stream=sys.stderr, format="%(name)s: %(message)s")
    try:
        ckpt, run_dir = resolve_checkpoint(args.target)
        cfg = run_config(run_dir)
        settings = data_settings(cfg)
        root = resolve_data_root(args.data_root, cfg)
        if args.curve and run_dir is None:
            raise ValueError("--curve needs a run folder (or a checkpoint inside RUN/checkpoints/)")
    except (FileNotFoundError, ValueError) as exc:
        print(f"diagnostics: error: {exc}", file=sys.stderr)
        return 2
    log.info("checkpoint %s, data %s", ckpt, root)
    summary = run_diagnostics(ckpt, root, settings, args.scenes, args.resolution, args.probe_samples)
    if args.curve:
        summary["curve"] = training_curve(run_dir, root, settings, args.curve_scenes, args.resolution)
    summary = to_json(summary)
    if args.out:
        with atomic_path(Path(args.out)) as tmp:
            tmp.write_text(json.dumps(summary, indent=1) + "\n")
    print(json.dumps(summary, allow_nan=False))
    return 0


if __name__ == "__main__":
    sys.exit(main())
