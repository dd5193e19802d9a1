"""Benchmark the MoReMouse network: parameter counts, one training step (time, peak RSS),
inference per frame and NeRF ray throughput, for model/tiny.yaml and model/paper.yaml.

Prints one JSON object on the last line. CPU by default (``--device cuda`` on a GPU box). The
paper decoder's 12 transformer layers over 3·64² tokens take minutes per step on a 2-core CPU,
so ``--paper-layers`` (default 1) runs fewer of them; the JSON says how many were run and also
gives the measured time per layer. Peak RSS is the process maximum so far (ru_maxrss), measured
tiny first, then paper, so each figure covers its phase.
"""

from __future__ import annotations

import argparse
import json
import resource
import sys
import time
from pathlib import Path

import torch
from omegaconf import OmegaConf

from moremouse.cameras import orthogonal_eval_rig, sphere_rig
from moremouse.models import MoReMouseNet

CONFIGS = Path(__file__).resolve().parents[1] / "src" / "moremouse" / "configs" / "model"


def log(msg: str) -> None:
    """Progress on stderr, so a run cut short still shows how far it got."""
    print(f"[bench_model {time.strftime('%H:%M:%S')}] {msg}", file=sys.stderr, flush=True)


def rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # Linux: KiB


def sync(device: str) -> None:
    if device.startswith("cuda"):
        torch.cuda.synchronize()


def input_camera(size: int, device: str) -> dict:
    """The input camera's K / t / R keywords (a lifted model, e.g. the tiny config, needs them)."""
    inp = sphere_rig(1, resolution=size).to(device)
    return {"input_K": inp.K, "input_t": inp.t, "input_R": inp.R}


def train_step(net, opt, images, cams, pixels, device) -> float:
    net.train()
    sync(device)
    t = time.perf_counter()
    out = net(images, cams, pixels=pixels, **input_camera(images.shape[1], device))
    loss = sum(torch.nn.functional.mse_loss(out[k], torch.rand_like(out[k])) for k in ("rgb", "opacity"))
    if "embedding" in out:
        loss = loss + torch.nn.functional.mse_loss(out["embedding"], torch.rand_like(out["embedding"]))
    opt.zero_grad(set_to_none=True)
    loss.backward()
    opt.step()
    sync(device)
    return time.perf_counter() - t


@torch.no_grad()
def timed(fn, device) -> float:
    sync(device)
    t = time.perf_counter()
    fn()
    sync(device)
    return time.perf_counter() - t


@torch.no_grad()
def rays_per_second(net, triplanes, n_rays, device) -> float:
    net.eval()
    cams = sphere_rig(1, resolution=512).to(device)
    pix = torch.rand(1, n_rays, 2, device=device) * 512
    return n_rays / timed(lambda: net.render(triplanes, cams, pixels=pix), device)


def bench_tiny(device: str, views: int) -> dict:
    cfg = OmegaConf.load(CONFIGS / "tiny.yaml")
    net = MoReMouseNet.from_config(cfg).to(device)
    res = int(cfg.render_resolution)
    s = cfg.encoder.image_size
    opt = torch.optim.AdamW(net.parameters(), lr=1e-4)
    img = torch.rand(1, s, s, 3, device=device)
    cams = sphere_rig(views, resolution=res).to(device)
    train_step(net, opt, img, cams, None, device)  # warm-up (allocator, kernels)
    steps = [train_step(net, opt, img, cams, None, device) for _ in range(3)]
    peak = rss_mb()
    net.eval()
    eval_cams = orthogonal_eval_rig(resolution=128).to(device)
    cam = input_camera(s, device)
    encode = lambda: net.encode(img, cam["input_K"], cam["input_t"], cam["input_R"])  # noqa: E731
    infer = [timed(lambda: net.render(encode(), eval_cams), device) for _ in range(2)]
    with torch.no_grad():
        tri = encode()  # (a pixel-aligned model's triplanes carry the image features: no copies)
    return {
        "parameters": net.num_parameters(),
        "train_step_s": min(steps),
        "train_step": f"1 image {s}px, {views} view(s) x {res}x{res} rays x {cfg.renderer.num_samples} samples",
        "train_peak_rss_mb": round(peak, 1),
        "inference_s_per_frame": min(infer),
        "inference": "encode + 4 eval views at 128x128",
        "nerf_rays_per_s": round(rays_per_second(net, tri, 16384, device)),
    }


def bench_paper(device: str, layers: int, rays: int) -> dict:
    cfg = OmegaConf.load(CONFIGS / "paper.yaml")
    cfg.encoder.pretrained = None
    net = MoReMouseNet.from_config(cfg).to(device)
    params = net.num_parameters()
    log(f"paper built: {params}")
    full_layers = len(net.decoder.blocks)
    net.decoder.blocks = net.decoder.blocks[:layers]
    s = cfg.encoder.image_size
    img = torch.rand(1, s, s, 3, device=device)
    net.eval()
    view = sphere_rig(1, resolution=64).to(device)
    with torch.no_grad():
        t_tok = timed(lambda: net.encoder(img), device)
        tokens = net.encoder(img)
        t_dec = timed(lambda: net.decoder(tokens), device)
        tri = net.decoder(tokens)
        t_view = timed(lambda: net.render(tri, view), device)
    log(f"paper inference: encoder {t_tok:.1f}s, decoder ({layers} layers) {t_dec:.1f}s, 64x64 view {t_view:.1f}s")
    opt = torch.optim.AdamW([p for p in net.parameters() if p.requires_grad], lr=1e-5)
    cams = sphere_rig(1, resolution=int(cfg.render_resolution)).to(device)
    pix = torch.rand(1, rays, 2, device=device) * cams.width
    step = train_step(net, opt, img, cams, pix, device)
    return {
        "parameters": params,
        "decoder_layers_run": f"{layers} of {full_layers}",
        "train_step_s": step,
        "train_step": f"1 image {s}px, {rays} rays x {cfg.renderer.num_samples} samples, grad checkpointing",
        "train_peak_rss_mb": round(rss_mb(), 1),
        "encoder_s": t_tok,
        "decoder_s_per_layer_eval": t_dec / max(layers, 1),
        "render_64x64_view_s": t_view,
        "inference_s_per_frame": t_tok + t_dec + t_view,
        "inference_s_per_frame_all_layers_est": t_tok + t_dec / max(layers, 1) * full_layers + t_view,
        "inference": "encode + one 64x64 view (est. extrapolates the decoder layers linearly)",
        "nerf_rays_per_s": round(rays_per_second(net, tri, 4096, device)),
    }


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--tiny-views", type=int, default=1)
    ap.add_argument("--paper-layers", type=int, default=1)
    ap.add_argument("--paper-rays", type=int, default=4096)
    ap.add_argument("--skip-paper", action="store_true")
    a = ap.parse_args(argv)
    torch.manual_seed(0)
    result = {"device": a.device, "torch_threads": torch.get_num_threads(), "tiny": bench_tiny(a.device, a.tiny_views)}
    if not a.skip_paper:
        log(f"tiny: {json.dumps(result['tiny'])}")
        result["paper"] = bench_paper(a.device, a.paper_layers, a.paper_rays)
    print(json.dumps(result), flush=True)


if __name__ == "__main__":
    main(sys.argv[1:])
