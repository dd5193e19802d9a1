"""Benchmark AGAM (issue #13 §5) on this CPU: the avatar's training step and peak memory, its render of
64 dense views at 256² and 800², and the dense-view generation rate from the avatar against the mesh
source at the tiny data config. The last printed line is JSON.

- Training step: the embedded default avatar (``avatar=tiny`` with ``experiment=agam``'s ``avatar``
  overrides, U = 128) on the embedded default's body (procedural, ``target_vertices: 2000``), one frame,
  ``views_per_step`` = 2 DANNCE-like views at the synthetic capture's size (``experiment=agam``); target = the textured mesh rendered in those views with
  soft silhouettes (as the synthetic capture). Step = forward + splat + AvatarLoss (L1 + SSIM + TV;
  LPIPS absent without the trunk) + backward + Adam. Median of ``--steps`` after one warm-up;
  peak memory = ru_maxrss after the steps and its growth over the peak before the first step
  (Python-side tracemalloc does not see torch's allocations).
- Render: :class:`moremouse.avatar.source.AvatarSource` (the ``scene_source`` ``agam``) on the dense
  sphere rig (64 views, radius / FOV of the paper) at 256² and 800²: s/view, number of Gaussians.
- Generation: ``DenseViewGenerator.write`` of the first train shard (``--scenes`` scenes of
  ``data=tiny``: 8 views at 128², PNG encoding and tar writing included) with the avatar source and
  with the mesh source, both on the avatar's body, in scenes/min.

The avatar is untrained unless ``--ckpt`` names a trained ``agam`` checkpoint of the same body (the
render cost depends on the Gaussians' sizes and opacities, not on their colours).

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/bench_agam.py [--quick] [--ckpt RUN/checkpoints/last.ckpt]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import tempfile
import time
from pathlib import Path

import torch
from omegaconf import OmegaConf

BODY = {"name": "procedural", "target_vertices": 2000}
PRIOR = {"name": "synthetic", "seed": 0}
CONFIGS = Path(__file__).resolve().parents[1] / "src" / "moremouse" / "configs"


def rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def experiment_node(key: str) -> dict:
    """A plain node of ``experiment=agam`` (its own keys, above the ``avatar=tiny`` defaults)."""
    node = OmegaConf.load(CONFIGS / "experiment" / "agam.yaml").get(key)
    return OmegaConf.to_container(node, resolve=False) if node is not None else {}


def avatar_cfg(quick: bool) -> dict:
    cfg = OmegaConf.to_container(OmegaConf.load(CONFIGS / "avatar" / "tiny.yaml"), resolve=True)
    cfg.update(experiment_node("avatar"))
    if quick:
        cfg.update(uv_resolution=32, depth=2, base_channels=4, style_dim=8)
    return cfg


def training_step(quick: bool, steps: int) -> dict:
    """Median AGAM step time (s) and peak RSS growth (MB) of the embedded default avatar."""
    from moremouse.avatar import AvatarLoss, build_avatar
    from moremouse.capture.synth import capture_cameras
    from moremouse.registry import build

    cfg = avatar_cfg(quick)
    torch.manual_seed(0)
    avatar = build_avatar(cfg, BODY)
    crit = AvatarLoss(**{k: v for k, v in cfg["loss"].items()})
    side = int(experiment_node("avatar_data")["synthetic"]["image_size"]) if not quick else 96
    cams = capture_cameras(image_size=side)[:2]  # the synthetic capture's rig and size
    pose = avatar.body.rest_params(1)
    pose.translation = torch.tensor([[0.0, 0.0, 30.0]])
    with torch.no_grad():  # ground truth: the textured mesh in the same views, over the avatar's background
        body = avatar.body
        verts = body(pose).vertices[0]
        mesh = build("renderer", "mesh", soft_silhouette=True)(
            verts, body.faces, cams, uvs=body.uvs, uv_faces=body.uv_faces, texture=body.texture,
            background=torch.tensor(avatar.background))
    target = {"rgb": mesh["rgb"].float(), "mask": mesh["alpha"].float()}
    opt = torch.optim.Adam(avatar.parameters(), lr=5e-3)

    def step() -> float:
        t0 = time.perf_counter()
        gauss = avatar(pose)
        total, _ = crit(avatar.splat(gauss, 0, cams), target, gauss)
        opt.zero_grad()
        total.backward()
        opt.step()
        return time.perf_counter() - t0

    rss0 = rss_mb()  # peak so far (body, embedding, target render); the steps' own peak is measured above it
    step()  # warm-up
    times = [step() for _ in range(steps)]
    return {"avatar": f"tiny (U={cfg['uv_resolution']}, supersample {cfg.get('supersample', 1)})",
            "gaussians": avatar.num_gaussians,
            "parameters": sum(p.numel() for p in avatar.parameters()), "views_per_step": 2,
            "image": [cams.height, cams.width], "mask_fraction": round(float((target["mask"] > 0.5).float().mean()), 4),
            "steps": steps, "step_s_median": round(statistics.median(times), 4),
            "step_s_min": round(min(times), 4), "peak_rss_growth_mb": round(rss_mb() - rss0, 1),
            "peak_rss_mb": round(rss_mb(), 1)}


def save_checkpoint(path: Path, quick: bool) -> Path:
    """An untrained ``agam`` checkpoint in the format the system writes."""
    from moremouse.avatar import build_avatar

    cfg = avatar_cfg(quick)
    torch.manual_seed(0)
    avatar = build_avatar(cfg, BODY)
    torch.save({"state_dict": {f"avatar.{k}": v for k, v in avatar.state_dict().items()},
                "hyper_parameters": {"avatar": cfg, "body": BODY}, "global_step": 0}, path)
    return path


def tiny_generation(source: dict, scenes: int) -> dict:
    data = OmegaConf.to_container(OmegaConf.load(CONFIGS / "data" / "tiny.yaml"), resolve=True)
    gen = data["generation"]
    gen["source"] = {**gen["source"], **source}
    gen["scenes_per_shard"] = scenes
    return gen


def render_times(ckpt: Path, resolutions, views: int) -> list:
    """s/view of the avatar source over ``views`` dense-sphere views at each resolution."""
    from moremouse.cameras import sphere_rig
    from moremouse.data.generate import build_source

    src = build_source(tiny_generation({"name": "agam", "ckpt": str(ckpt)}, 1), BODY, PRIOR, "cpu")
    rows = []
    for res in resolutions:
        cams = sphere_rig(views, resolution=res)
        src.render_scene(0, cams[:1])  # warm-up
        t0 = time.perf_counter()
        out = src.render_scene(1, cams)
        dt = time.perf_counter() - t0
        rows.append({"resolution": res, "views": views, "gaussians": src.num_gaussians, "seconds": round(dt, 2),
                     "s_per_view": round(dt / views, 4),
                     "mask_fraction": round(float((out["mask"] > 0.5).float().mean()), 4)})
    return rows


def generation_rate(ckpt: Path, scenes: int, tmp: Path) -> dict:
    """scenes/min writing the first train shard of data=tiny with each source (same body)."""
    from moremouse.cameras import sphere_rig
    from moremouse.data.generate import DenseViewGenerator

    res = {}
    for name, source in (("agam", {"name": "agam", "ckpt": str(ckpt)}), ("mesh_body", {"name": "mesh_body"})):
        gen = tiny_generation(source, scenes)
        g = DenseViewGenerator(gen, BODY, PRIOR, tmp / name, device="cpu")
        g.source.render_scene(0, sphere_rig(1, resolution=32))  # builds the source and warms up
        t0 = time.perf_counter()
        g.write(0)
        dt = time.perf_counter() - t0
        res[name] = {"scenes": scenes, "views_per_scene": gen["train"]["views_per_scene"],
                     "resolution": gen["resolution"], "seconds": round(dt, 2),
                     "scenes_per_min": round(60.0 * scenes / dt, 2)}
    res["avatar_over_mesh"] = round(res["agam"]["scenes_per_min"] / res["mesh_body"]["scenes_per_min"], 3)
    return res


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="tiny sizes (a check that the script runs)")
    ap.add_argument("--ckpt", default=None, help="a trained agam checkpoint (body procedural, 2000 vertices)")
    ap.add_argument("--steps", type=int, default=None)
    ap.add_argument("--scenes", type=int, default=None)
    args = ap.parse_args()
    torch.set_num_threads(int(os.environ.get("OMP_NUM_THREADS", "1")))
    steps = args.steps or (2 if args.quick else 5)
    scenes = args.scenes or (1 if args.quick else 4)
    views, resolutions = (4, [64, 128]) if args.quick else (64, [256, 800])
    out = {"threads": torch.get_num_threads(), "load_average": [round(x, 2) for x in os.getloadavg()],
           "training_step": training_step(args.quick, steps)}
    with tempfile.TemporaryDirectory() as d:
        ckpt = Path(args.ckpt) if args.ckpt else save_checkpoint(Path(d) / "agam.ckpt", args.quick)
        out["checkpoint"] = "given" if args.ckpt else "untrained"
        out["render_64_views"] = render_times(ckpt, resolutions, views)
        out["generation"] = generation_rate(ckpt, scenes, Path(d))
    out["load_average_end"] = [round(x, 2) for x in os.getloadavg()]
    print(json.dumps(out))


if __name__ == "__main__":
    main()
