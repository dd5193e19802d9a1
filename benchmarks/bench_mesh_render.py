"""Benchmark the pure-PyTorch mesh renderer on the 28.8k-face MAMMAL mouse at 512x512 (one view).

Reports forward and forward+backward medians, peak RSS, and the speed ratio against trimesh ray
casting of the same depth map. trimesh's rtree ray caster is far too slow (and memory hungry)
for all 512² rays (~0.15 s per ray on this mesh), so it is timed on the rays of a window in the
middle of the image, in batches of 64, and scaled up linearly; the JSON says how many were timed.
The last printed line is a JSON summary.

    python benchmarks/bench_mesh_render.py [--res 512] [--runs 5] [--threads 2] [--tile 8]
"""

from __future__ import annotations

import argparse
import json
import math
import resource
import statistics
import time

import numpy as np
import torch


def load_mesh():
    """MAMMAL rest mesh in mm (vertices.txt is in decimetres), or an icosphere stand-in."""
    from moremouse.utils.paths import assets_dir

    root = assets_dir()
    if root is not None and (root / "mammal_mouse/mouse_txt/vertices.txt").exists():
        v = np.loadtxt(root / "mammal_mouse/mouse_txt/vertices.txt") * 100.0
        f = np.loadtxt(root / "mammal_mouse/mouse_txt/faces_vert.txt", dtype=np.int64)
        return v, f, "mammal_mouse/mouse_txt (28.8k faces)"
    import trimesh

    m = trimesh.creation.icosphere(subdivisions=6, radius=50.0)  # 81920 faces, note below
    return np.asarray(m.vertices), np.asarray(m.faces), "SYNTHETIC icosphere: MAMMAL asset not found"


def framing_camera(v: np.ndarray, res: int):
    """One camera seeing the mouse from its side and a little above (the long axis spans the image)."""
    from moremouse.cameras import Cameras, look_at
    from moremouse.cameras.rigs import intrinsics_from_fov

    c = torch.tensor(0.5 * (v.min(0) + v.max(0)), dtype=torch.float32)
    radius = float(np.linalg.norm(v - c.numpy(), axis=1).max())
    fov = 30.0
    dist = radius / math.sin(math.radians(fov / 2)) / 0.9
    d = torch.tensor([1.0, -0.15, 0.45])
    eye = c + dist * d / d.norm()
    R, t = look_at(eye[None], c)
    cam = Cameras(intrinsics_from_fov(fov, res, res, 1), R, t, res, res, near=1.0, far=1e5)
    uv, _ = cam.project(torch.tensor(v, dtype=torch.float32))  # zoom so the mesh spans 90% of the image
    lo, hi = uv[0].amin(0), uv[0].amax(0)
    s = 0.9 * res / float((hi - lo).max())
    K = cam.K.clone()
    K[:, :2, :2] *= s
    K[0, :2, 2] = res / 2 - s * (0.5 * (lo + hi) - cam.K[0, :2, 2])
    return Cameras(K, R, t, res, res, near=1.0, far=1e5)


def median_time(fn, runs: int) -> float:
    fn()  # warm-up
    ts = []
    for _ in range(runs):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return statistics.median(ts)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--res", type=int, default=512)
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--tile", type=int, default=8)
    ap.add_argument("--trimesh-rays", type=int, default=256, help="rays timed for trimesh (a centred square)")
    ap.add_argument("--device", default="cpu")
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    from moremouse.render.mesh import MeshRenderer

    v, f, source = load_mesh()
    cams = framing_camera(v, a.res).to(a.device)
    V = torch.tensor(v, dtype=torch.float32, device=a.device)
    F = torch.tensor(f, device=a.device)
    col = ((V - V.min(0).values) / (V.max(0).values - V.min(0).values)).contiguous()
    r = MeshRenderer(tile_size=a.tile)
    sync = torch.cuda.synchronize if a.device.startswith("cuda") else (lambda: None)

    def fwd():
        with torch.no_grad():
            r(V, F, cams, vertex_colors=col)
        sync()

    Vg = V.clone().requires_grad_(True)

    def fwd_bwd():
        out = r(Vg, F, cams, vertex_colors=col)
        (out["rgb"].mean() + out["alpha"].mean()).backward()
        sync()

    t_fwd, t_fb = median_time(fwd, a.runs), median_time(fwd_bwd, a.runs)
    out = r(V, F, cams)
    coverage = float(out["mask"].mean())

    import trimesh

    mesh = trimesh.Trimesh(v, f, process=False)
    o, d = cams.to("cpu").pixel_rays()
    side = max(1, int(math.isqrt(a.trimesh_rays)))
    win = torch.arange(side) + (a.res - side) // 2
    sel = (win[:, None] * a.res + win[None]).reshape(-1)
    hit = []
    t0 = time.perf_counter()
    for s in range(0, sel.numel(), 64):
        b = sel[s:s + 64]
        _, ray, _ = mesh.ray.intersects_location(o[0, b].numpy(), d[0, b].numpy(), multiple_hits=False)
        hit.append(ray + s)
    t_tri_sub = time.perf_counter() - t0
    ray = np.concatenate(hit)
    t_tri = t_tri_sub * (a.res * a.res) / sel.numel()
    # agreement on the timed rays (sanity that both compute the same depth map)
    ref = np.zeros(sel.numel(), bool)
    ref[ray] = True
    ours = out["mask"][0, ..., 0].reshape(-1)[sel.to(out["mask"].device)].cpu().numpy() > 0
    iou = float((ref & ours).sum() / max((ref | ours).sum(), 1))

    summary = {
        "mesh": source, "faces": int(f.shape[0]), "vertices": int(v.shape[0]), "resolution": a.res,
        "device": a.device, "threads": a.threads, "tile_size": a.tile, "mask_coverage": round(coverage, 4),
        "forward_s_median": round(t_fwd, 4), "forward_backward_s_median": round(t_fb, 4),
        "peak_rss_mb": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1),
        "trimesh_rays_timed": int(sel.numel()), "trimesh_s_timed": round(t_tri_sub, 3),
        "trimesh_s_extrapolated_full": round(t_tri, 3), "speedup_vs_trimesh": round(t_tri / t_fwd, 2),
        "mask_iou_vs_trimesh_on_timed_rays": round(iou, 4),
    }
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
