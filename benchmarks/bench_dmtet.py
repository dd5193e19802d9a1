"""Benchmark the explicit-mesh (DMTet) stage against the NeRF stage: one training step of the tiny
systems (``experiment=full``: stage 1 as configured, stage 2 = ``stage2/tiny.yaml``) on real
dense-view batches, forward + backward + optimizer step, and the stage-2 phases (grid query,
marching tets, rasterization, shading, regularisers).

    python benchmarks/bench_dmtet.py [--ckpt RUN/checkpoints/last.ckpt] [--steps 6] [--threads 2]

With ``--ckpt`` both systems start from those stage-1 weights (a trained surface: the realistic
case); otherwise from random init (the first DMTet surfaces are then noise). Median over
``--steps`` steps after 2 warm-up steps; wall and process-CPU seconds; the load average is
recorded because other processes on the box slow every figure. Prints one JSON object last.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time

import torch


def compose(overrides):
    from hydra import compose as hcompose, initialize_config_module

    with initialize_config_module(config_module="moremouse.configs", version_base=None):
        return hcompose("train", overrides=["experiment=full", "paths.output_dir=/tmp/bench_dmtet", *overrides])


def build(cfg):
    from moremouse.registry import build as rbuild

    return rbuild("system", cfg.system, model=cfg.model, loss=cfg.loss, optim=cfg.optim, visuals={},
                  fg_ray_fraction=float(cfg.get("fg_ray_fraction", 0.5)))


def time_steps(system, batches, steps):
    opt = torch.optim.AdamW(system.parameters(), lr=1e-4)
    system.train()
    system.log = lambda *a, **k: None  # no trainer attached
    wall, cpu = [], []
    for i in range(steps + 2):
        batch = batches[i % len(batches)]
        t, c = time.perf_counter(), time.process_time()
        loss = system.training_step(batch, i)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        if i >= 2:
            wall.append(time.perf_counter() - t)
            cpu.append(time.process_time() - c)
    return {"wall_s": round(statistics.median(wall), 4), "cpu_s": round(statistics.median(cpu), 4)}


def phases(system, batch):
    """Seconds of each DMTet phase in one no-grad forward."""
    from moremouse.systems.targets import target_cameras

    net, r = system.net, system.net.renderer
    out = {}
    with torch.no_grad():
        t = time.perf_counter()
        tri = net.encode(batch["input_rgb"], batch["input_K_pre"], batch["input_t"], batch["input_R"])
        field = net.conditioned_field(tri)
        out["encode_s"] = time.perf_counter() - t
        t = time.perf_counter()
        grid = r.grid(r.grid_resolution, tri.device, torch.float32)
        s, verts, band, cross = r.grid_values(field, tri, grid)
        out["grid_query_s"] = time.perf_counter() - t
        from moremouse.geometry.marching_tets import marching_tets

        t = time.perf_counter()
        meshes = [marching_tets(verts[i], s[i], cross[i]) for i in range(s.shape[0])]
        out["marching_tets_s"] = time.perf_counter() - t
        cams = target_cameras(batch, system.render_resolution)
        t = time.perf_counter()
        geo = [r._rasterize(m.verts, m.faces, cams[i]) for i, m in enumerate(meshes)]
        out["rasterize_s"] = time.perf_counter() - t
        t = time.perf_counter()
        r._shade(field, tri, geo, torch.ones(3))
        out["shade_s"] = time.perf_counter() - t
        out["faces_per_scene"] = statistics.mean(m.faces.shape[0] for m in meshes)
        out["band_vertices_per_scene"] = float(band.sum(1).float().mean())
    return {k: round(v, 4) for k, v in out.items()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--ckpt", default=None)
    ap.add_argument("--steps", type=int, default=6)
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    from moremouse.baselines.moremouse_method import load_network
    from moremouse.registry import build_from_cfg
    from moremouse.systems.stages import init_stage2, stage2_config

    cfg = compose([])
    cfg2 = stage2_config(cfg)
    dm = build_from_cfg("dataset", {"name": cfg.data.name}, data=cfg.data, body=cfg.body, pose_prior=cfg.pose_prior,
                        data_dir=str(cfg.paths.data_dir))
    dm.prepare_data()
    dm.setup("fit")
    it = iter(dm.train_dataloader())
    batches = [next(it) for _ in range(4)]
    s1, s2 = build(cfg), build(cfg2)
    if args.ckpt:
        s1.net.load_state_dict(load_network(args.ckpt).state_dict())
    init_stage2(s2.net, s1.net)
    res = {"threads": args.threads, "ckpt": args.ckpt, "batch_size": int(batches[0]["input_rgb"].shape[0]),
           "stage2_grid": int(s2.net.renderer.grid_resolution), "stage2_render": int(s2.render_resolution)}
    res["stage1_step"] = time_steps(s1, batches, args.steps)
    print(f"stage 1 (NeRF) step: {res['stage1_step']}")
    res["stage2_step"] = time_steps(s2, batches, args.steps)
    print(f"stage 2 (DMTet) step: {res['stage2_step']}")
    res["stage2_phases"] = phases(s2, batches[0])
    print(f"stage 2 phases: {res['stage2_phases']}")
    res["stage2_over_stage1"] = round(res["stage2_step"]["wall_s"] / res["stage1_step"]["wall_s"], 2)
    res["loadavg_1min"] = round(os.getloadavg()[0], 2)
    print(json.dumps(res))


if __name__ == "__main__":
    main()
