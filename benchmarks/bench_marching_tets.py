"""Benchmark differentiable marching tetrahedra (moremouse.geometry.marching_tets) at 32/64/128 cells.

Field: an ellipsoid SDF with a sine ripple, on a Kuhn tet grid whose vertices are moved by a
random deformation of up to ±0.1 cell (as a DMTet deformation head would), both as leaf tensors
that require grad. Forward = marching_tets; forward+backward = marching_tets + mesh area (the loss)
+ backward to the sdf and the deformation. Times are medians over ``--runs`` after one warm-up.

Memory: on CUDA, ``torch.cuda.max_memory_allocated`` minus the allocation before the steps (the
extra tensors a step needs). On CPU there is no torch-level peak counter: the peak resident set
size (``VmHWM``) is reset through ``/proc/self/clear_refs`` just before one step (grid, sdf and
deformation already built; freed heap pages handed back first with glibc's ``malloc_trim`` so
the step has to fault its memory in again) and the figure is that peak minus the resident size
then (``VmRSS``): the extra memory of the step, allocator slack included. Where the reset is
refused (not Linux, no permission) it falls back to ``ru_maxrss`` growth, and the JSON says so.

Prints human lines, then one JSON object as the last line.

    python benchmarks/bench_marching_tets.py [--res 32 64 128] [--runs 3] [--device cpu|cuda] [--threads N]

On a shared 2-core box, 2 torch threads under load can be 10-20x slower than 1 (OpenMP spin
waits); the JSON records the thread count and the 1-minute load average.
"""

from __future__ import annotations

import argparse
import ctypes
import json
import os
import resource
import statistics
import time

import torch


def sync(device: str) -> None:
    if device.startswith("cuda"):
        torch.cuda.synchronize()


def _status_mb(key: str) -> float:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith(key + ":"):
                return int(line.split()[1]) / 1024.0  # kB
    raise KeyError(key)


def reset_peak() -> tuple:
    """Hand freed heap pages back, reset the CPU peak RSS if the kernel allows; (method, baseline MB)."""
    try:
        ctypes.CDLL("libc.so.6").malloc_trim(0)
    except (OSError, AttributeError):
        pass
    try:
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")
        return "VmHWM after reset minus VmRSS before", _status_mb("VmRSS")
    except OSError:
        return "ru_maxrss growth (peak reset refused)", resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def peak_mb() -> float:
    try:
        return _status_mb("VmHWM")
    except (OSError, KeyError):
        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def setup(res: int, device: str):
    """Grid verts (N,3), tets (T,4), sdf (N,) and deformation (N,3) leaves on ``device``."""
    from moremouse.geometry import tet_grid

    verts, tets = tet_grid(res, device=device)
    g = torch.Generator().manual_seed(0)
    deform = (0.2 * (2.0 / res) * (torch.rand(verts.shape, generator=g) - 0.5)).to(device).requires_grad_()
    scale = torch.tensor([1.0, 1.4, 1.2], device=device)
    sdf = 0.55 - (verts * scale).norm(dim=1) + 0.03 * torch.sin(8 * verts[:, 0]) * torch.cos(6 * verts[:, 1])
    return verts, tets, sdf.detach().requires_grad_(), deform


def step(verts, tets, sdf, deform, backward: bool):
    from moremouse.geometry import marching_tets
    from moremouse.render.mesh.shading import face_normals

    out = marching_tets(verts + deform, sdf, tets)
    if backward:
        area = 0.5 * face_normals(out.verts[None], out.faces, unit=False).norm(dim=-1).sum()
        area.backward()
    return out


def timed(fn, device: str, runs: int) -> float:
    fn()
    sync(device)
    times = []
    for _ in range(runs):
        t0 = time.perf_counter()
        fn()
        sync(device)
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def peak_extra_mb(fn, device: str):
    """Run fn(); (its peak extra memory in MB, how it was measured)."""
    if device.startswith("cuda"):
        torch.cuda.synchronize()
        torch.cuda.reset_peak_memory_stats()
        base = torch.cuda.memory_allocated()
        fn()
        torch.cuda.synchronize()
        return (torch.cuda.max_memory_allocated() - base) / 2 ** 20, "cuda max_memory_allocated delta"
    method, base = reset_peak()
    fn()
    return peak_mb() - base, method


def measure(res: int, device: str, runs: int) -> dict:
    """One resolution: median times (s), peak extra memory of one step (MB), mesh size."""
    verts, tets, sdf, deform = setup(res, device)

    def forward():
        with torch.no_grad():
            return step(verts, tets, sdf, deform, False)

    def forward_backward():
        sdf.grad = deform.grad = None
        return step(verts, tets, sdf, deform, True)

    fwd = timed(forward, device, runs)
    both = timed(forward_backward, device, runs)
    mem_fwd, method = peak_extra_mb(forward, device)
    mem_both, _ = peak_extra_mb(forward_backward, device)
    out = forward()
    return dict(res=res, grid_verts=len(verts), grid_tets=len(tets), mesh_verts=len(out.verts),
                mesh_faces=len(out.faces), forward_s=fwd, forward_backward_s=both, memory=method,
                peak_mb_forward=round(mem_fwd, 1), peak_mb_forward_backward=round(mem_both, 1))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--res", type=int, nargs="+", default=[32, 64, 128])
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu")
    ap.add_argument("--threads", type=int, default=0, help="torch threads (0: leave torch's default)")
    args = ap.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    rows = []
    for res in args.res:
        row = measure(res, args.device, args.runs)
        rows.append(row)
        print(f"res {res:4d}: {row['grid_tets']:>9d} tets -> {row['mesh_faces']:>7d} faces | forward "
              f"{row['forward_s'] * 1e3:8.1f} ms, +backward {row['forward_backward_s'] * 1e3:8.1f} ms | peak "
              f"+{row['peak_mb_forward']:.0f} / +{row['peak_mb_forward_backward']:.0f} MB", flush=True)
    print(json.dumps(dict(benchmark="marching_tets", device=args.device, threads=torch.get_num_threads(),
                          runs=args.runs, loadavg_1min=os.getloadavg()[0], results=rows)))


if __name__ == "__main__":
    main()
