"""Benchmark the pure-torch Gaussian rasteriser on CPU (2 threads).

Scene: N Gaussians on the surface of a mouse-sized ellipsoid that fills ~30% of the image, seen
from the paper's dense-view camera distance/FOV; splat standard deviations of 0.5-1.5 px
(1-3 px footprint). Reports forward and forward+backward time, peak RSS growth, and the speed-up
over the brute-force per-pixel reference on a small scene. The last printed line is JSON.

    .venv/bin/python benchmarks/bench_gaussians.py [--quick]
"""

from __future__ import annotations

import argparse
import gc
import json
import math
import resource
import time

import torch

from moremouse.cameras import PAPER_FOV_DEG, PAPER_RADIUS, sphere_rig
from moremouse.render.gaussians import rasterize_bruteforce, rasterize_torch


def mouse_scene(n: int, resolution: int, fill: float = 0.3, seed: int = 0):
    """Gaussians on an ellipsoid (aspect 2.2:1:0.9, like a mouse body) whose silhouette covers ``fill``
    of the image seen from the dense-view rig; returns (means, quats, scales, opacities, colors)."""
    g = torch.Generator().manual_seed(seed)
    view_w = 2 * PAPER_RADIUS * math.tan(math.radians(PAPER_FOV_DEG) / 2)  # world width seen at the centre
    ax = torch.tensor([2.2, 1.0, 0.9])
    k = math.sqrt(fill * view_w ** 2 / (math.pi * ax[0] * ax[1]))  # side view silhouette ~ π·a·b
    d = torch.randn(n, 3, generator=g)
    means = d / d.norm(dim=-1, keepdim=True) * ax * k
    quats = torch.randn(n, 4, generator=g)
    quats = quats / quats.norm(dim=-1, keepdim=True)
    px = view_w / resolution
    scales = (0.5 + torch.rand(n, 3, generator=g)) * px
    opac = 0.3 + 0.7 * torch.rand(n, generator=g)
    colors = torch.rand(n, 3, generator=g)
    return means, quats, scales, opac, colors


def side_camera(resolution: int):
    cams = sphere_rig(8, resolution=resolution, include_poles=False)
    return cams[[int(torch.argmin(cams.centers[:, 2].abs()))]]  # the most horizontal view


def rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def timed(fn, reps: int):
    fn()  # warm-up
    best = float("inf")
    for _ in range(reps):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def run_case(n: int, res: int, reps: int, fn=rasterize_torch) -> dict:
    cam = side_camera(res)
    params = [p.requires_grad_() for p in mouse_scene(n, res)]

    def fwd():
        with torch.no_grad():
            return fn(*params, cam.viewmats, cam.K, res, res)

    def fwd_bwd():
        out = fn(*params, cam.viewmats, cam.K, res, res)
        loss = out["colors"].square().mean() + out["alpha"].mean() + out["depth"].mean()
        loss.backward()
        for p in params:
            p.grad = None

    gc.collect()
    rss0 = rss_mb()
    t_f = timed(fwd, reps)
    t_fb = timed(fwd_bwd, reps)
    out = fwd()
    return {"n": n, "res": res, "forward_s": round(t_f, 4), "forward_backward_s": round(t_fb, 4),
            "peak_rss_growth_mb": round(rss_mb() - rss0, 1),
            "intersections": out.get("num_intersections"), "coverage": round(float((out["alpha"] > 0.5).float().mean()), 3)}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="10k@256 only, one repetition")
    args = ap.parse_args()
    torch.set_num_threads(2)
    cases = [(10_000, 256)] if args.quick else [(10_000, 256), (10_000, 512), (50_000, 256), (50_000, 512)]
    results = []
    for n, res in cases:
        results.append(run_case(n, res, 1 if args.quick or n * res > 10_000 * 256 else 2))
        print(results[-1], flush=True)
    # Speed-up over the brute-force reference on a scene small enough for it (B·H·W·N floats).
    small = (2_000, 96)
    tiled = run_case(*small, 2)
    brute = run_case(*small, 1, fn=rasterize_bruteforce)
    summary = {"device": "cpu", "threads": torch.get_num_threads(), "cases": results,
               "reference_scene": {"n": small[0], "res": small[1], "tiled_fb_s": tiled["forward_backward_s"],
                                   "bruteforce_fb_s": brute["forward_backward_s"],
                                   "speedup_fb": round(brute["forward_backward_s"] / tiled["forward_backward_s"], 1),
                                   "speedup_f": round(brute["forward_s"] / tiled["forward_s"], 1)},
               "target_10k_256_fb_under_2s": next(r["forward_backward_s"] for r in results
                                                  if r["n"] == 10_000 and r["res"] == 256) < 2.0}
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
