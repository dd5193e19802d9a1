"""Why does a MoReMouse config not learn? Overfit N training scenes and measure (issue #19 §2).

    python scripts/diagnose_training.py [--scenes 1 8] [--steps 300] [--every 100] [--out FILE.json]
        [OVERRIDE ...]          # Hydra overrides of moremouse-train, e.g. experiment=full model.field.width=64

For each N in ``--scenes`` a fresh system (the composed ``moremouse-train`` config) is trained
``--steps`` steps on the first N training scenes only (random input / target views of those
scenes, the config's ray patches and objective, AdamW at the config's lr, constant after its
warm-up). Every ``--every`` steps, and at the end, it prints:

- ``fit``: on those N scenes' own views (every view as target, first view as input, whole 64²
  renders): RGB PSNR, mask IoU, embedding PSNR inside the ground-truth mask;
- ``grad``: each loss term's gradient norm at the features head's output layer, split into its
  RGB rows and its embedding rows, on one training batch (so each term's share of the gradient
  that reaches the embedding channels);
- ``flat``: the objective's value for the ground truth itself against the ground truth with the
  embedding replaced by its mean foreground colour (the "flat" solution), per term: what the
  objective gains from a correct embedding over a flat one.

The JSON summary is the last line printed.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import torch

CONFIG_DIR = Path(__file__).resolve().parents[1] / "src" / "moremouse" / "configs"


def compose(overrides):
    from hydra import compose as hydra_compose
    from hydra import initialize_config_dir

    from moremouse.configs import register_resolvers

    register_resolvers()
    with initialize_config_dir(str(CONFIG_DIR), version_base=None):
        return hydra_compose("train", overrides=list(overrides))


def build(cfg):
    from moremouse.data.datamodule import DenseViewDataModule
    from moremouse.registry import build as build_component

    dm = DenseViewDataModule.from_config(cfg, progress=False)
    dm.setup()
    system = build_component("system", cfg.system, model=cfg.model, loss=cfg.loss, optim=cfg.optim,
                             visuals={"out_dir": None}, fg_ray_fraction=float(cfg.get("fg_ray_fraction", 0.5)))
    return dm, system


def features_output_layer(system):
    """The last Linear of the field's features head (rows 0-2 RGB, 3.. embedding)."""
    head = system.net.field.heads["features"]
    return [m for m in head if isinstance(m, torch.nn.Linear)][-1]


@torch.no_grad()
def fit_scores(system, dataset, scenes, resolution: int = 64):
    """Mean RGB PSNR, mask IoU and embedding PSNR inside the mask over every view of ``scenes``,
    each predicted from the scene's view 0."""
    from moremouse.cameras import Cameras
    from moremouse.data.dataset import collate_scenes
    from moremouse.metrics import psnr
    from moremouse.metrics.embedding import masked_psnr
    from moremouse.metrics.image import mask_iou
    from moremouse.systems.targets import resize_targets, target_cameras

    system.eval()
    out = {"psnr": [], "iou": [], "emb_psnr_mask": []}
    for s in scenes:
        meta = dataset.reader.meta(dataset.indices[s])
        nviews = len(Cameras.from_dict(meta["cameras"]))
        old = dataset.choose_views
        dataset.choose_views = lambda index, n=nviews: [0] + list(range(nviews))
        try:
            batch = collate_scenes([dataset[s]])
        finally:
            dataset.choose_views = old
        tri = system.net.encode(batch["input_rgb"], batch["input_K_pre"], batch["input_t"], batch["input_R"])
        pred = system.net.render_world(tri, target_cameras(batch, resolution), batch["input_R"])
        tgt = resize_targets(batch, resolution)
        p_rgb, t_rgb = pred["rgb"][0].clamp(0, 1), tgt["rgb"][0]
        out["psnr"].append(float(psnr(p_rgb, t_rgb).mean()))
        out["iou"].append(float(mask_iou(pred["opacity"][0], tgt["mask"][0]).mean()))
        if "embedding" in pred and "embedding" in tgt:
            out["emb_psnr_mask"].append(float(masked_psnr(pred["embedding"][0].clamp(0, 1), tgt["embedding"][0],
                                                          tgt["mask"][0]).mean()))
    system.train()
    return {k: round(sum(v) / len(v), 3) if v else None for k, v in out.items()}


def term_gradients(system, batch):
    """{term: {"rgb": |∂(w·L)/∂W_rgb|, "embedding": |∂(w·L)/∂W_emb|}} at the features output layer."""
    from moremouse.systems.moremouse_system import objective_inputs

    layer = features_output_layer(system)
    pred, target = system._render_batch(batch, random_rays=True)
    p, t = objective_inputs(pred, target)
    crit = system.criterion
    res = {}
    for label, term in crit.terms.items():
        w = float(crit.weights[label])
        if w == 0:
            continue
        value = w * term(p, t)
        if not value.requires_grad:
            continue
        g = torch.autograd.grad(value, layer.weight, retain_graph=True, allow_unused=True)[0]
        if g is None:
            res[label] = {"rgb": 0.0, "embedding": 0.0, "value": float(value)}
            continue
        res[label] = {"rgb": float(g[:3].norm()), "embedding": float(g[3:].norm()) if g.shape[0] > 3 else None,
                      "value": round(float(value), 5)}
    emb_total = sum(v["embedding"] or 0.0 for v in res.values())
    for v in res.values():
        v["embedding_share"] = round((v["embedding"] or 0.0) / emb_total, 3) if emb_total > 0 else None
    return res


def flat_solution(system, batch):
    """Objective terms (weighted) of the ground truth and of the ground truth with a flat embedding."""
    from moremouse.systems.targets import flatten_views

    _, target = system._render_batch(batch, random_rays=True)
    t = flatten_views(target)  # the image terms only (a surface_color term needs the field)
    if "embedding" not in t:
        return None
    truth = {**t, "opacity": t["mask"]}
    m = t["mask"]
    mean_fg = (t["embedding"] * m).sum((0, 1, 2)) / m.sum().clamp_min(1)
    bg = t["embedding"] * (1 - m)  # background as in the target (the renderer composites over it)
    flat = {**truth, "embedding": mean_fg * m + bg}
    crit = system.criterion
    out = {}
    for name, pred in (("truth", truth), ("flat", flat)):
        out[name] = {k: round(float(crit.weights[k]) * float(term(pred, t)), 5) for k, term in crit.terms.items()
                     if float(crit.weights[k]) != 0 and not hasattr(term, "surface_samples")}
    out["flat_minus_truth_total"] = round(sum(out["flat"].values()) - sum(out["truth"].values()), 5)
    out["foreground_fraction"] = round(float(m.mean()), 3)
    return out


def overfit(cfg, n_scenes: int, steps: int, every: int, seed: int = 0):
    from moremouse.data.dataset import collate_scenes

    torch.manual_seed(seed)
    dm, system = build(cfg)
    data = dm.datasets["train"]
    scenes = list(range(min(n_scenes, len(data))))
    opt = torch.optim.AdamW(system.parameters(), lr=float(cfg.optim.lr),
                            weight_decay=float(cfg.optim.get("weight_decay", 0.0)))
    warm = int(cfg.optim.get("warmup_steps", 0))
    bs = min(int(cfg.data.loader.batch_size), len(scenes))
    g = torch.Generator().manual_seed(seed)
    history, t0 = [], time.perf_counter()
    system.train()
    for step in range(1, steps + 1):
        for grp in opt.param_groups:
            grp["lr"] = float(cfg.optim.lr) * min(1.0, step / max(warm, 1))
        pick = torch.randperm(len(scenes), generator=g)[:bs].tolist()
        batch = collate_scenes([data[scenes[i]] for i in pick])
        loss = _loss(system, batch)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        if step % every == 0 or step == steps:
            rec = {"step": step, "loss": round(float(loss.detach()), 5), "s": round(time.perf_counter() - t0, 1),
                   "fit": fit_scores(system, data, scenes[:8])}
            rec["grad"] = term_gradients(system, batch)
            if step == steps:
                rec["flat"] = flat_solution(system, batch)
            history.append(rec)
            print(json.dumps({"scenes": len(scenes), **rec}), flush=True)
    return history


def _loss(system, batch):
    from moremouse.systems.moremouse_system import objective_inputs

    pred, target = system._render_batch(batch, random_rays=bool(system.rays_per_view or system.patch_size))
    total, _ = system.criterion(*objective_inputs(pred, target))
    return total


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scenes", type=int, nargs="+", default=[1, 8])
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--every", type=int, default=100)
    ap.add_argument("--out", type=Path, default=None)
    ap.add_argument("overrides", nargs="*", help="moremouse-train overrides (default: experiment=full)")
    args = ap.parse_args(argv)
    overrides = args.overrides or ["experiment=full"]
    cfg = compose(overrides)
    summary = {"overrides": overrides, "runs": {}}
    for n in args.scenes:
        hist = overfit(cfg, n, args.steps, args.every)
        summary["runs"][str(n)] = {"final": hist[-1], "curve": [{k: h[k] for k in ("step", "loss", "fit")} for h in hist]}
    if args.out:
        args.out.write_text(json.dumps(summary, indent=1))
    print(json.dumps({n: r["final"]["fit"] for n, r in summary["runs"].items()} | {"overrides": overrides}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
