"""Benchmark 256³ isosurface extraction: dense (TripoSR-style) against coarse-to-fine.

Field (nothing is trained): the project's triplane MLP, ``MultiHeadMLPField(in_channels=40,
width=64, trunk_layers=9, head_layers=0, heads=("density",))`` (TripoSR-sized decoder) at its
random initialisation, on random triplanes ``randn(1, 3, 40, 64, 64)`` (radius 0.87), gives
high-frequency bumps; a smooth analytic blob gives the field a surface. The queried value is

    q(x) = 10 · blob(x) + noise · (f(x) − mean_f) / std_f,   level 0, inside q > 0,

with f the raw density head, mean_f / std_f measured on 4096 uniform points, and blob(x) =
max over parts of (1 − distance ratio): a body ellipsoid, a head ellipsoid and a thin tail
capsule (radius 0.02, under one coarse cell of 0.0276 at coarse 64) — a mouse-like stand-in.

Dense path: query all ``res``³ lattice points, then ``skimage.measure.marching_cubes`` (what
TripoSR does). Coarse-to-fine: :func:`moremouse.geometry.extract_isosurface` with ``coarse``, once
per ``--margins`` value (0 = plain sign test; 1 = also refine coarse cells with a corner within one
noise standard deviation of the level). Reports the times, the speed-ups, the fraction of points
queried and the chamfer / Hausdorff distance between each coarse-to-fine mesh's vertices and the
dense mesh's. The random field makes small floaters (islands under a coarse cell); with margin 0
the coarse pass can miss some of them, which shows as a large Hausdorff distance at a tiny
chamfer. Human lines, then one JSON object as the last line.

    python benchmarks/bench_mesh_extraction.py [--res 256] [--coarse 64] [--margins 0 1] [--threads N]
"""

from __future__ import annotations

import argparse
import json
import os
import time

import torch

from moremouse.geometry import chamfer_distance, extract_isosurface
from moremouse.models.field import MultiHeadMLPField

RADIUS = 0.87


def blob(p: torch.Tensor) -> torch.Tensor:
    """Mouse-like analytic shape, > 0 inside: p (N, 3) -> (N,)."""
    def ellipsoid(c, r):
        return 1 - ((p - torch.tensor(c)) / torch.tensor(r)).norm(dim=1)

    a, b = torch.tensor([-0.35, 0.0, -0.05]), torch.tensor([-0.8, 0.15, -0.25])
    t = (((p - a) @ (b - a)) / (b - a).dot(b - a)).clamp(0, 1)
    tail = 1 - (p - (a + t[:, None] * (b - a))).norm(dim=1) / 0.02
    body = ellipsoid([0.0, 0.0, 0.0], [0.42, 0.2, 0.18])
    head = ellipsoid([0.45, 0.0, 0.06], [0.17, 0.12, 0.12])
    return torch.maximum(torch.maximum(body, head), tail)


def make_query(noise: float, seed: int = 0):
    """The benchmark field q: points (N, 3) -> (N,) (see the module docstring)."""
    g = torch.Generator().manual_seed(seed)
    torch.manual_seed(seed)
    field = MultiHeadMLPField(in_channels=40, radius=RADIUS, width=64, trunk_layers=9, head_layers=0,
                              embedding_channels=0, heads=("density",)).eval()
    planes = torch.randn(1, 3, 40, 64, 64, generator=g)
    with torch.no_grad():
        probe = field(planes, (torch.rand(1, 4096, 3, generator=g) * 2 - 1) * RADIUS)["density"].reshape(-1)
    mean, std = float(probe.mean()), float(probe.std())

    def query(p: torch.Tensor) -> torch.Tensor:
        f = field(planes, p[None], heads=("density",))["density"].reshape(-1)
        return 10.0 * blob(p) + noise * (f - mean) / std

    return query


def run(query, res: int, coarse, chunk: int, margin: float = 0.0) -> tuple:
    t0 = time.perf_counter()
    verts, faces, stats = extract_isosurface(query, res, level=0.0, bound=RADIUS, coarse=coarse, chunk=chunk,
                                             margin=margin)
    stats["total_seconds"] = time.perf_counter() - t0
    return verts, faces, stats


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--res", type=int, default=256)
    ap.add_argument("--coarse", type=int, default=64)
    ap.add_argument("--chunk", type=int, default=262144)
    ap.add_argument("--margins", type=float, nargs="+", default=[0.0, 1.0])
    ap.add_argument("--noise", type=float, default=1.0, help="weight of the normalised random field")
    ap.add_argument("--threads", type=int, default=0, help="torch threads (0: leave torch's default)")
    ap.add_argument("--skip-dense", action="store_true", help="quick check: coarse-to-fine only")
    args = ap.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    query = make_query(args.noise)
    cell = 2 * RADIUS / (args.res - 1)
    print(f"{args.res}³ lattice over [-{RADIUS}, {RADIUS}]³ (fine cell {cell:.4f}), coarse {args.coarse}³, "
          f"{torch.get_num_threads()} threads", flush=True)
    result = dict(benchmark="mesh_extraction", res=args.res, coarse=args.coarse, threads=torch.get_num_threads(),
                  noise=args.noise, loadavg_1min=os.getloadavg()[0], coarse_to_fine=[])
    meshes = []
    for margin in args.margins:
        vc, fc, sc = run(query, args.res, args.coarse, args.chunk, margin)
        print(f"coarse-to-fine (margin {margin:g}): {sc['total_seconds']:.2f} s (query {sc['query_seconds']:.2f} s "
              f"for {sc['points_queried']} points = {100 * sc['fraction']:.1f} %, marching cubes "
              f"{sc['mc_seconds']:.2f} s), {len(vc)} verts / {len(fc)} faces", flush=True)
        result["coarse_to_fine"].append(dict(margin=margin, **sc))
        meshes.append(vc)
    if not args.skip_dense:
        vd, fd, sd = run(query, args.res, None, args.chunk)
        print(f"dense: {sd['total_seconds']:.2f} s (query {sd['query_seconds']:.2f} s for "
              f"{sd['points_queried']} points, marching cubes {sd['mc_seconds']:.2f} s), "
              f"{len(vd)} verts / {len(fd)} faces", flush=True)
        result["dense"] = sd
        for row, vc in zip(result["coarse_to_fine"], meshes):
            chamfer, hausdorff = chamfer_distance(vd, vc)
            row.update(speedup=sd["total_seconds"] / row["total_seconds"], chamfer=chamfer, hausdorff=hausdorff,
                       hausdorff_fine_cells=hausdorff / cell)
            print(f"margin {row['margin']:g}: speed-up {row['speedup']:.2f}x; chamfer {chamfer:.2e}, "
                  f"Hausdorff {hausdorff:.2e} ({hausdorff / cell:.2f} fine cells)", flush=True)
    print(json.dumps(result))


if __name__ == "__main__":
    main()
