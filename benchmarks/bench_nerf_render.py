"""NeRF rendering speed (issue #10 §5, issue #19 §4): the dense path against TripoSR's renderer at
identical work, without and with autograd, empty-space skipping + early ray termination on a
trained checkpoint, and one training step of the embedded default.

    python benchmarks/bench_nerf_render.py [--ckpt RUN/checkpoints/last.ckpt] [--data-root DIR]
        [--scenes 12] [--reps 3] [--threads 1] [--grad-resolution 64] [--train-steps 8]
    TRIPOSR_PATH=/path/to/TripoSR python benchmarks/bench_nerf_render.py ...

1. Dense, synthetic: a random 3×40×64² triplane, concatenated features, a 9×64 SiLU MLP, 128
   samples in radius 0.87, one 128² view (the paper's dense-view camera, every ray crosses the
   sphere), 8192 rays per field call, no autograd. Ours with ``occupancy: false`` and with the
   default skipping (a random field is dense everywhere: nothing to skip, so this shows the
   skipping path's overhead); TripoSR's ``TriplaneNeRFRenderer`` + ``NeRFMLP`` with the same
   weights when ``TRIPOSR_PATH`` points to a TripoSR checkout whose imports resolve (its
   ``tsr/utils.py`` imports rembg, trimesh, imageio, omegaconf and PIL; the renderer needs
   einops); otherwise the dense figure alone with a note. TripoSR samples a cube, we a sphere:
   same sample count, slightly different images.
1b. Forward + backward, synthetic: the same work on a ``--grad-resolution``² view (64²: 4096
   rays, one chunk; autograd keeps every sample's activations, so a 128² view needs ~10 GB),
   loss = Σ rendered RGB, gradients to the MLP's weights and to the triplanes (as in training,
   where they flow on to the encoder), bin midpoints on both sides, ours with ``occupancy:
   false`` (renders with autograd are dense anyway).
2. Trained: with ``--ckpt``, held-out scenes of the dataset it was trained on (eval split, every
   target view at its native size), rendered dense (``occupancy: false``) and with skipping,
   interleaved; rays/s both ways, the per-scene speed-up, and the PSNR of the skipping render's
   RGB (and embedding) against the dense render.
3. Training step: with ``--train-steps N``, ``moremouse-train experiment=full``'s stage-1 step
   (the tiny model, a batch of 4 scenes of the dataset in the user cache, one 32² patch per
   target view): ``training_step`` + backward + an AdamW step, the median over N batches after
   one warm-up step (batches loaded beforehand; no Trainer, logger or scheduler).

Figures are medians over interleaved repetitions of wall and process-CPU time (other processes
slow every figure alike; the load average is recorded). Prints one JSON object last.
"""

from __future__ import annotations

import argparse
import importlib
import json
import math
import os
import statistics
import sys
import time
from pathlib import Path

import torch
from torch import nn


def timed(fn):
    w, c = time.perf_counter(), time.process_time()
    out = fn()
    return out, time.perf_counter() - w, time.process_time() - c


def psnr(a, b) -> float:
    mse = float(((a.float() - b.float()) ** 2).mean())
    return 10 * math.log10(1.0 / max(mse, 1e-12))


def load_triposr():
    """(TriplaneNeRFRenderer, NeRFMLP) from ``TRIPOSR_PATH``, or (None, note)."""
    path = os.environ.get("TRIPOSR_PATH")
    if not path:
        return None, "TRIPOSR_PATH not set: no TripoSR comparison"
    sys.path.insert(0, str(Path(path).expanduser()))
    try:
        ren = importlib.import_module("tsr.models.nerf_renderer").TriplaneNeRFRenderer
        mlp = importlib.import_module("tsr.models.network_utils").NeRFMLP
    except ImportError as exc:
        return None, f"TripoSR at {path} does not import here ({exc}); install its requirements"
    return (ren, mlp), None


# -- 1. dense, synthetic ---------------------------------------------------------------------------

def synthetic_setup(res: int, channels: int = 40, samples: int = 128, chunk: int = 8192):
    from moremouse.cameras.rigs import sphere_rig
    from moremouse.models import MultiHeadMLPField, NeRFRenderer

    torch.manual_seed(0)
    tri = torch.randn(1, 3, channels, 64, 64) * 0.5
    fld = MultiHeadMLPField(channels, width=64, trunk_layers=9, head_layers=0, embedding_channels=0,
                            heads=["density", "features"]).eval()
    kw = dict(num_samples=samples, density_activation="exp", chunk_size=chunk)
    dense = NeRFRenderer(occupancy=False, **kw).eval()
    skip = NeRFRenderer(occupancy=True, **kw).eval()
    return tri, fld, dense, skip, sphere_rig(1, resolution=res)


def triposr_twin(classes, fld: nn.Module, channels: int, samples: int, chunk: int):
    """TripoSR's renderer and MLP with our field's weights (density and colour in one output layer)."""
    ren_cls, mlp_cls = classes
    mlp = mlp_cls({"in_channels": 3 * channels, "n_neurons": 64, "n_hidden_layers": 9, "activation": "silu"}).eval()
    theirs = [m for m in mlp.layers if isinstance(m, nn.Linear)]
    ours = [m for m in fld.trunk if isinstance(m, nn.Linear)]
    heads = [fld.heads["density"][0], fld.heads["features"][0]]
    with torch.no_grad():
        for a, b in zip(theirs[:-1], ours):
            a.weight.copy_(b.weight)
            a.bias.copy_(b.bias)
        theirs[-1].weight.copy_(torch.cat([h.weight for h in heads]))
        theirs[-1].bias.copy_(torch.cat([h.bias for h in heads]))
    ren = ren_cls({"radius": 0.87, "feature_reduction": "concat", "density_activation": "exp",
                   "num_samples_per_ray": samples}).eval()
    ren.set_chunk_size(chunk * samples)  # its chunks count points
    return ren, mlp


@torch.no_grad()
def bench_dense(res: int, reps: int, classes) -> dict:
    tri, fld, dense, skip, cam = synthetic_setup(res)
    runs = {"ours_dense": lambda: dense(fld, tri, cam)["rgb"], "ours_skipping": lambda: skip(fld, tri, cam)["rgb"]}
    if classes is not None:
        ren, mlp = triposr_twin(classes, fld, 40, 128, 8192)
        o, d = cam.pixel_rays()
        o, d = o[0].view(res, res, 3), d[0].view(res, res, 3)
        runs["triposr"] = lambda: ren(mlp, tri[0], o, d)
    times = {k: [] for k in runs}
    for _ in range(reps):
        for name, fn in runs.items():
            _, w, c = timed(fn)
            times[name].append((w, c))
    rays = res * res
    out = {}
    for name, t in times.items():
        w, c = statistics.median(x[0] for x in t), statistics.median(x[1] for x in t)
        out[name] = {"wall_s": round(w, 3), "cpu_s": round(c, 3), "rays_per_s_wall": round(rays / w),
                     "rays_per_s_cpu": round(rays / c)}
    if "triposr" in out:
        out["speedup_vs_triposr_cpu"] = round(out["triposr"]["cpu_s"] / out["ours_dense"]["cpu_s"], 2)
        out["speedup_vs_triposr_wall"] = round(out["triposr"]["wall_s"] / out["ours_dense"]["wall_s"], 2)
    return out


def bench_grad(res: int, reps: int, classes) -> dict:
    """Forward + backward at identical work: loss = Σ rendered RGB, gradients to the field's
    weights and to the triplanes (as in training, where they flow on to the encoder). Bin
    midpoints on both sides (eval mode, autograd on), occupancy off (renders with autograd are
    dense anyway)."""
    tri, fld, dense, _, cam = synthetic_setup(res)
    tri.requires_grad_(True)

    def ours():
        dense(fld, tri, cam)["rgb"].sum().backward()

    runs = {"ours": ours}
    if classes is not None:
        ren, mlp = triposr_twin(classes, fld, 40, 128, 8192)
        o, d = cam.pixel_rays()
        o, d = o[0].view(res, res, 3), d[0].view(res, res, 3)
        tri0 = tri.detach()[0].clone().requires_grad_(True)
        runs["triposr"] = lambda: ren(mlp, tri0, o, d).sum().backward()
    times = {k: [] for k in runs}
    for _ in range(reps):
        for name, fn in runs.items():
            _, w, c = timed(fn)
            times[name].append((w, c))
    out = {}
    for name, t in times.items():
        w, c = statistics.median(x[0] for x in t), statistics.median(x[1] for x in t)
        out[name] = {"wall_s": round(w, 3), "cpu_s": round(c, 3), "rays_per_s_wall": round(res * res / w),
                     "rays_per_s_cpu": round(res * res / c)}
    if "triposr" in out:
        out["speedup_vs_triposr_cpu"] = round(out["triposr"]["cpu_s"] / out["ours"]["cpu_s"], 2)
        out["speedup_vs_triposr_wall"] = round(out["triposr"]["wall_s"] / out["ours"]["wall_s"], 2)
    return out


# -- 2. a trained checkpoint -----------------------------------------------------------------------

class CountingField(nn.Module):
    """Passes queries through to ``field`` and counts the points asked about."""

    def __init__(self, field: nn.Module):
        super().__init__()
        self.field, self.points = field, 0

    def forward(self, triplanes, points, heads=None):
        self.points += points.shape[0] * points.shape[1]
        return self.field(triplanes, points, heads=heads)


def load_trained(ckpt: str, data_root, scenes: int):
    from moremouse.baselines.moremouse_method import load_network
    from moremouse.data.dataset import DenseViewDataset
    from moremouse.evaluation.diagnostics import resolve_data_root, run_config

    net = load_network(ckpt)
    cfg = run_config(Path(ckpt).resolve().parent.parent)
    root = resolve_data_root(data_root, cfg)
    sample = (cfg or {}).get("data", {}).get("sample", {}) or {}
    size = sample.get("input_size") or [getattr(net.encoder, "image_size", None)] * 2
    ds = DenseViewDataset(str(root), "eval", num_target_views=None, deterministic=True,
                          input_fraction=float(sample.get("input_fraction", 0.75)),
                          input_size=tuple(int(x) for x in size) if size[0] else None)
    picks = sorted({round(i * len(ds) / scenes) for i in range(min(scenes, len(ds)))})
    return net, ds, picks, root


def _inputs(batch):
    return batch["input_rgb"], batch["input_K_pre"], batch["input_t"], batch["input_R"]


def render_both(net, batch, reps: int, order_flip: bool) -> dict:
    """Dense and skipping renders of one scene's target views, interleaved ``reps`` times."""
    from moremouse.systems.targets import target_cameras

    tri = net.encode(*_inputs(batch))
    cams = target_cameras(batch)
    base = net.conditioned_field
    res = {"dense": [], "skip": []}
    outs, points = {}, {}
    for r in range(reps):
        for mode in (("skip", "dense") if (r % 2 == 1) != order_flip else ("dense", "skip")):
            net.renderer.occupancy = mode == "skip"
            counter = CountingField(base(tri))
            net.conditioned_field = lambda _t, c=counter: c
            try:
                outs[mode], w, c = timed(lambda: net.render_world(tri, cams, batch["input_R"]))
            finally:
                del net.conditioned_field  # back to the bound method
            res[mode].append((w, c))
            points[mode] = counter.points
    grid = net.renderer.occupancy_grid(base(tri), tri)
    d, s = outs["dense"], outs["skip"]
    row = {k: {"wall_s": statistics.median(x[0] for x in v), "cpu_s": statistics.median(x[1] for x in v)}
           for k, v in res.items()}
    row.update(rays=int(d["rgb"][..., 0].numel()), psnr_rgb=psnr(d["rgb"], s["rgb"]),
               max_abs_rgb=float((d["rgb"] - s["rgb"]).abs().max()),
               max_abs_opacity=float((d["opacity"] - s["opacity"]).abs().max()), occupied=float(grid.float().mean()),
               queried=points["skip"] / points["dense"])
    if "embedding" in d:
        row["psnr_embedding"] = psnr(d["embedding"], s["embedding"])
    return row


@torch.no_grad()
def bench_trained(ckpt: str, data_root, scenes: int, reps: int, options=()) -> dict:
    from torch.utils.data import default_collate

    net, ds, picks, root = load_trained(ckpt, data_root, scenes)
    net.eval()
    for kv in options:  # e.g. occupancy_threshold=0.003
        key, value = kv.split("=", 1)
        setattr(net.renderer, key, type(getattr(net.renderer, key))(value))
    rows = []
    for i, idx in enumerate(picks):
        row = render_both(net, default_collate([ds[idx]]), reps, order_flip=i % 2 == 1)
        rows.append(row)
        print(f"  scene {idx:3d}: dense {row['dense']['cpu_s']:.3f} s, skipping {row['skip']['cpu_s']:.3f} s "
              f"(CPU), x{row['dense']['cpu_s'] / row['skip']['cpu_s']:.2f}, PSNR {row['psnr_rgb']:.1f} dB, "
              f"max |diff| {row['max_abs_rgb']:.4f}, occupied {row['occupied']:.3f}, "
              f"queried {row['queried']:.3f} of dense (grid included)", flush=True)
    med = lambda key: statistics.median(key(r) for r in rows)  # noqa: E731
    ren = net.renderer
    return {
        "checkpoint": str(ckpt), "data_root": str(root), "scenes": picks, "views_per_scene": ds.num_target_views,
        "image_size": list(ds[picks[0]]["target_rgb"].shape[1:3]), "num_samples": ren.num_samples,
        "rays_per_s_dense_cpu": round(med(lambda r: r["rays"] / r["dense"]["cpu_s"])),
        "rays_per_s_skip_cpu": round(med(lambda r: r["rays"] / r["skip"]["cpu_s"])),
        "rays_per_s_dense_wall": round(med(lambda r: r["rays"] / r["dense"]["wall_s"])),
        "rays_per_s_skip_wall": round(med(lambda r: r["rays"] / r["skip"]["wall_s"])),
        "speedup_cpu_median": round(med(lambda r: r["dense"]["cpu_s"] / r["skip"]["cpu_s"]), 2),
        "speedup_wall_median": round(med(lambda r: r["dense"]["wall_s"] / r["skip"]["wall_s"]), 2),
        "speedup_cpu_min": round(min(r["dense"]["cpu_s"] / r["skip"]["cpu_s"] for r in rows), 2),
        "psnr_rgb_min": round(min(r["psnr_rgb"] for r in rows), 1),
        "psnr_rgb_median": round(med(lambda r: r["psnr_rgb"]), 1),
        "psnr_embedding_min": round(min(r["psnr_embedding"] for r in rows), 1) if "psnr_embedding" in rows[0] else None,
        "max_abs_rgb": round(max(r["max_abs_rgb"] for r in rows), 4),
        "max_abs_opacity": round(max(r["max_abs_opacity"] for r in rows), 4),
        "occupied_fraction_median": round(med(lambda r: r["occupied"]), 4),
        "queried_fraction_median": round(med(lambda r: r["queried"]), 4),
        "renderer": {"grid_resolution": ren.grid_resolution(net.encode(*_inputs(default_collate([ds[0]])))),
                     **{k: getattr(ren, k) for k in ("occupancy_threshold", "occupancy_dilate",
                                                     "occupancy_dilate_threshold", "termination")}},
    }


# -- 3. one training step of the embedded default -------------------------------------------------

def bench_train_step(steps: int, overrides=()) -> dict:
    """``moremouse-train experiment=full``'s stage-1 step (the tiny model, a batch of 4 scenes of
    the user-cache dataset, one 32² patch per target view): training_step + backward + AdamW step,
    timed over ``steps`` batches after one warm-up step (the batches are loaded beforehand)."""
    import warnings

    from hydra import compose, initialize_config_module

    from moremouse.configs import register_resolvers
    from moremouse.registry import build, build_from_cfg

    register_resolvers()
    with initialize_config_module("moremouse.configs", version_base=None):
        cfg = compose(config_name="train", overrides=["experiment=full", *overrides])
    torch.manual_seed(int(cfg.seed))
    dm = build_from_cfg("dataset", {"name": cfg.data.name}, data=cfg.data, body=cfg.body, pose_prior=cfg.pose_prior,
                        data_dir=str(cfg.paths.data_dir))
    if not (dm.root / "manifest.json").is_file():
        raise SystemExit(f"no dataset at {dm.root}: run `moremouse-train experiment=full` once (it generates it)")
    system = build("system", cfg.system, model=cfg.model, loss=cfg.loss, optim=cfg.optim, visuals=None,
                   fg_ray_fraction=float(cfg.get("fg_ray_fraction", 0.5)))
    system.train()
    opt = torch.optim.AdamW(system.parameters(), lr=1e-4)
    loader = iter(dm.train_dataloader())
    batches = [next(loader) for _ in range(steps + 1)]
    def step(batch, i):
        loss = system.training_step(batch, i)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()

    times = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # self.log outside a Trainer
        for i, batch in enumerate(batches):
            _, w, c = timed(lambda: step(batch, i))
            if i:
                times.append((w, c))
    w, c = statistics.median(x[0] for x in times), statistics.median(x[1] for x in times)
    return {"experiment": "full", "overrides": list(overrides), "batch_size": int(batches[0]["input_rgb"].shape[0]),
            "steps": steps, "step_wall_s": round(w, 3), "step_cpu_s": round(c, 3),
            "steps_per_min_wall": round(60 / w, 1)}


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--ckpt", default=None, help="trained MoReMouse checkpoint (section 2)")
    ap.add_argument("--data-root", default=None, help="dense-view dataset (default: the run's own)")
    ap.add_argument("--scenes", type=int, default=12, help="held-out scenes, evenly spread over the eval split")
    ap.add_argument("--reps", type=int, default=3, help="interleaved repetitions of each measurement")
    ap.add_argument("--resolution", type=int, default=128, help="side of the synthetic view")
    ap.add_argument("--set", nargs="*", default=[], help="renderer options for section 2, key=value")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--grad-resolution", type=int, default=64,
                    help="side of the synthetic view for forward + backward (its graph holds every sample)")
    ap.add_argument("--no-synthetic", action="store_true", help="skip section 1")
    ap.add_argument("--train-steps", type=int, default=0,
                    help="section 3: time this many training steps of experiment=full (0: skip)")
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    result = {"benchmark": "nerf_render", "threads": args.threads, "torch": torch.__version__,
              "load_average_start": [round(x, 2) for x in os.getloadavg()]}
    classes, note = load_triposr()
    print(f"1. dense, synthetic ({args.resolution}² view, 128 samples, 9×64 MLP, {args.reps} reps)")
    if note:
        print(f"  note: {note}")
        result["triposr_note"] = note
    dense = {} if args.no_synthetic else bench_dense(args.resolution, args.reps, classes)
    for name in ("ours_dense", "ours_skipping", "triposr"):
        if name in dense:
            d = dense[name]
            print(f"  {name:14s} {d['rays_per_s_cpu']:7d} rays/s CPU, {d['rays_per_s_wall']:7d} wall")
    if "speedup_vs_triposr_cpu" in dense:
        print(f"  ours dense / TripoSR: x{dense['speedup_vs_triposr_cpu']} (CPU), "
              f"x{dense['speedup_vs_triposr_wall']} (wall)")
    result["synthetic"] = dense
    if not args.no_synthetic:
        print(f"1b. forward + backward, synthetic ({args.grad_resolution}² view, loss = Σ rgb)")
        grad = bench_grad(args.grad_resolution, args.reps, classes)
        for name in ("ours", "triposr"):
            if name in grad:
                g = grad[name]
                print(f"  {name:14s} {g['rays_per_s_cpu']:7d} rays/s CPU, {g['rays_per_s_wall']:7d} wall")
        if "speedup_vs_triposr_cpu" in grad:
            print(f"  ours / TripoSR: x{grad['speedup_vs_triposr_cpu']} (CPU), "
                  f"x{grad['speedup_vs_triposr_wall']} (wall)")
        result["synthetic_grad"] = grad
    if args.ckpt:
        print(f"2. trained checkpoint {args.ckpt}: dense vs skipping")
        tr = bench_trained(args.ckpt, args.data_root, args.scenes, args.reps, args.set)
        print(f"  dense {tr['rays_per_s_dense_cpu']} rays/s, skipping {tr['rays_per_s_skip_cpu']} rays/s (CPU); "
              f"speed-up x{tr['speedup_cpu_median']} median (min x{tr['speedup_cpu_min']}); PSNR vs dense "
              f"min {tr['psnr_rgb_min']} dB, median {tr['psnr_rgb_median']} dB, max |diff| {tr['max_abs_rgb']} "
              f"(opacity {tr['max_abs_opacity']})")
        result["trained"] = tr
    else:
        print("2. trained checkpoint: skipped (pass --ckpt RUN/checkpoints/last.ckpt)")
    if args.train_steps:
        print(f"3. training step of experiment=full ({args.train_steps} steps)")
        ts = bench_train_step(args.train_steps)
        print(f"  {ts['step_wall_s']:.3f} s wall, {ts['step_cpu_s']:.3f} s CPU per step "
              f"({ts['steps_per_min_wall']} steps/min)")
        result["train_step"] = ts
    result["load_average_end"] = [round(x, 2) for x in os.getloadavg()]
    print(json.dumps(result))
    return result


if __name__ == "__main__":
    main()
