"""Benchmark the geodesic embedding on the full 14522-vertex MAMMAL mesh (18 components).

Prints progress lines, then one JSON line (last line): per-stage wall time, peak RSS,
normalized stress, correlation. Needs ../shared/assets (or $MOREMOUSE_ASSETS).

    .venv/bin/python benchmarks/bench_embedding.py [--method heat] [--iterations 20]
"""

from __future__ import annotations

import argparse
import json
import resource
import sys
import time


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--method", default="heat", choices=["heat", "dijkstra"])
    p.add_argument("--loss", default="stress", help="embedding_loss key")
    p.add_argument("--iterations", type=int, default=20)
    a = p.parse_args()

    import torch

    from moremouse.embedding import compute_embedding
    from moremouse.embedding.mesh import load_mesh_file
    from moremouse.utils.paths import asset

    t = time.perf_counter()
    V, F = load_mesh_file(asset("mammal_mouse/mouse_txt"))
    load_s = time.perf_counter() - t
    print(f"mesh: {len(V)} vertices, {len(F)} faces (load {load_s:.1f}s)", file=sys.stderr)
    res = compute_embedding(V * 100.0, F, method=a.method, loss={"name": a.loss, "iterations": a.iterations})
    ru = resource.getrusage(resource.RUSAGE_SELF)
    peak_mb = ru.ru_maxrss / 1024.0  # Linux: KiB
    out = {
        "mesh": "mammal_mouse/mouse_txt (full, with mouth parts)",
        "num_vertices": int(len(V)), "num_faces": int(len(F)), "num_components": res.num_components,
        "method": res.method, "iterations_run": len(res.history) - 1,
        "seconds": {k: round(v, 2) for k, v in res.timings.items()} | {"total": round(res.seconds, 2)},
        "cpu_seconds": round(ru.ru_utime + ru.ru_stime, 1),  # shows contention on a shared machine
        "torch_threads": torch.get_num_threads(),
        "peak_rss_mb": round(peak_mb, 1),
        "normalized_stress_mds": round(res.history[0], 5),
        "normalized_stress": round(res.stress, 5),
        "normalized_stress_history": [round(h, 4) for h in res.history],
        "pearson_correlation_all_pairs": round(res.correlation, 5),
    }
    print(json.dumps(out))


if __name__ == "__main__":
    main()
