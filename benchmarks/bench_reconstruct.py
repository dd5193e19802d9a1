"""Per-frame latency of ``moremouse-reconstruct`` for model/tiny.yaml and model/paper.yaml (random
init, ``model.encoder.pretrained=null``), split into preprocess / encode / mesh / renders / export.

Each stage runs the command's own code (``FramePipeline.preprocess`` with the ``grabcut`` segmenter
on a synthetic 640x480 photo, ``net.encode``, ``extract_isosurface`` + the vertex-colour query,
``render_sheet``, ``export_mesh`` + PNGs). A random network has no surface, so the mesh stage queries
the network's density at every point the coarse-to-fine extraction visits but takes the *shape*
from a mouse-sized ellipsoid (semi-axes 0.2 x 0.45 x 0.25): the work is that of a real mouse, the
network's answers are discarded. The paper decoder's 12 layers over 3·64² tokens take about a
minute on a 2-core CPU: ``--paper-layers`` runs fewer and the JSON also extrapolates to 12.

Prints one JSON object on the last line. CPU by default (``--device cuda`` on a GPU box).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch
from omegaconf import OmegaConf

from moremouse.geometry.extract import extract_isosurface
from moremouse.models import MoReMouseNet
from moremouse.reconstruct.config import ReconstructConfig
from moremouse.reconstruct.masks import build_segmenter
from moremouse.reconstruct.mesh import Mesh, density_query, export_mesh, vertex_features
from moremouse.reconstruct.pipeline import FramePipeline
from moremouse.reconstruct.views import render_sheet
from moremouse.utils.images import save_png

CONFIGS = Path(__file__).resolve().parents[1] / "src" / "moremouse" / "configs" / "model"
SEMI = (0.2, 0.45, 0.25)


def log(msg: str) -> None:
    print(f"[bench_reconstruct {time.strftime('%H:%M:%S')}] {msg}", file=sys.stderr, flush=True)


def sync(device: str) -> None:
    if device.startswith("cuda"):
        torch.cuda.synchronize()


def photo(h: int = 480, w: int = 640) -> np.ndarray:
    """A dark elliptic 'mouse' on a light, noisy floor (H,W,3) uint8."""
    rng = np.random.default_rng(0)
    yy, xx = np.mgrid[:h, :w]
    img = np.clip(215 + rng.normal(0, 6, (h, w, 3)), 0, 255)
    blob = ((xx - 0.55 * w) / (0.2 * w)) ** 2 + ((yy - 0.5 * h) / (0.1 * h)) ** 2 < 1
    img[blob] = (45, 38, 34)
    return img.astype(np.uint8)


def shaped(query, level: float):
    """The network's density at the points (cost paid, values dropped) + a mouse-sized ellipsoid at ``level``."""
    semi = torch.tensor(SEMI)

    def q(p):
        sigma = query(p)
        r2 = ((p / semi.to(p)) ** 2).sum(-1)
        return sigma * 0 + level * torch.exp(2.0 * (1 - r2))

    return q


def one_frame(pipe: FramePipeline, seg, img: np.ndarray, tmp: Path, cfg: ReconstructConfig) -> dict:
    dev, net, t = cfg.device, pipe.net, {}

    def tic():
        sync(dev)
        return time.perf_counter()

    t0 = tic()
    mask = seg(img)
    pre, pre_m, cam, _ = pipe.preprocess(img, mask)
    t1 = tic()
    with torch.no_grad():
        R = cam.R.to(dev)
        tri = net.encode(pre[None].to(dev), cam.K.to(dev), cam.t.to(dev), R)
        t2 = tic()
        field = net.conditioned_field(tri)
        m = cfg.mesh
        v, f, stats = extract_isosurface(shaped(density_query(net, field, tri, 0.87), m.level), m.resolution,
                                         level=m.level, bound=0.87, coarse=m.coarse, chunk=m.chunk, device=dev)
        feats = vertex_features(field, tri, torch.from_numpy(v).to(dev), m.chunk).cpu().numpy()
        mesh = Mesh(v, f, feats[:, :3], feats[:, 3:] if feats.shape[1] > 3 else None, "marching_cubes", stats)
        t3 = tic()
        sheet = render_sheet(mesh, cfg.views, dev)
        t4 = tic()
    export_mesh(mesh, tmp)
    for name, im in (("input", pre), ("input_mask", pre_m), ("mask", mask), ("views", sheet)):
        save_png(tmp / f"{name}.png", im)
    t5 = tic()
    t.update(preprocess=t1 - t0, encode=t2 - t1, mesh=t3 - t2, renders=t4 - t3, export=t5 - t4, total=t5 - t0,
             vertices=len(v), faces=len(f), points_queried=stats["points_queried"])
    return t


def bench(name: str, cfg_model, rc: ReconstructConfig, frames: int, layers: int = 0) -> dict:
    net = MoReMouseNet.from_config(cfg_model).to(rc.device).eval()
    full, params = len(net.decoder.blocks), net.num_parameters()["total"]
    if layers:
        net.decoder.blocks = net.decoder.blocks[:layers]
    settings = {"input_fraction": 0.75, "input_size": [int(net.encoder.image_size)] * 2, "background": [1.0] * 3}
    pipe, seg, img = FramePipeline(net, settings, rc), build_segmenter("grabcut", {}), photo()
    runs = []
    with tempfile.TemporaryDirectory() as d:
        one_frame(pipe, seg, img, Path(d), rc)  # warm-up (allocations, lazy imports)
        for i in range(frames):
            runs.append(one_frame(pipe, seg, img, Path(d), rc))
            log(f"{name} frame {i}: " + ", ".join(f"{k} {v:.2f}s" for k, v in runs[-1].items() if isinstance(v, float)))
    keys = ("preprocess", "encode", "mesh", "renders", "export", "total")
    res = {k: round(statistics.median(r[k] for r in runs), 3) for k in keys}
    res.update(parameters=params, decoder_layers_run=f"{len(net.decoder.blocks)} of {full}",
               vertices=runs[-1]["vertices"], faces=runs[-1]["faces"], points_queried=runs[-1]["points_queried"],
               frames=frames)
    if layers and layers < full:
        dec = time_decoder(net, rc.device)
        res["encode_extrapolated_to_all_layers"] = round(res["encode"] + (full - layers) * dec / layers, 2)
        res["total_extrapolated_to_all_layers"] = round(res["total"] + (full - layers) * dec / layers, 2)
    return res


def time_decoder(net, device: str) -> float:
    """Seconds of the decoder (the layers kept) on random tokens of the encoder's shape."""
    s = int(net.encoder.image_size)
    with torch.no_grad():
        tokens = net.encoder(torch.rand(1, s, s, 3, device=device))
        sync(device)
        t = time.perf_counter()
        net.decoder(tokens)
        sync(device)
    return time.perf_counter() - t


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--frames", type=int, default=3, help="timed frames per model (median reported)")
    ap.add_argument("--mesh-resolution", type=int, default=128)
    ap.add_argument("--coarse", type=int, default=48)
    ap.add_argument("--views-resolution", type=int, default=256)
    ap.add_argument("--paper-layers", type=int, default=12, help="decoder layers run for the paper model")
    ap.add_argument("--skip-paper", action="store_true")
    a = ap.parse_args()
    rc = ReconstructConfig.from_any({"device": a.device, "mesh": {"resolution": a.mesh_resolution, "coarse": a.coarse},
                                     "views": {"resolution": a.views_resolution}})
    out = {"device": a.device, "threads": torch.get_num_threads(), "load_average": os.getloadavg()[0],
           "mesh_resolution": a.mesh_resolution, "coarse": a.coarse, "views_resolution": a.views_resolution,
           "photo": "640x480, grabcut segmenter"}
    torch.manual_seed(0)
    out["tiny"] = bench("tiny", OmegaConf.load(CONFIGS / "tiny.yaml"), rc, a.frames)
    if not a.skip_paper:
        cfg = OmegaConf.load(CONFIGS / "paper.yaml")
        cfg.encoder.pretrained = None
        out["paper"] = bench("paper", cfg, rc, max(1, min(a.frames, 1)), a.paper_layers)
    print(json.dumps(out))


if __name__ == "__main__":
    main()
