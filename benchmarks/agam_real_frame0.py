"""AGAM on the real frame 0, every held-out view (issue #13 §3), against the textured MAMMAL mesh.

For each camera k: ``moremouse-train experiment=agam_real_frame0 holdout_camera=k`` (5 training views,
Ψ fitted to the frame's MAMMAL mesh, colours initialised from the real UV texture) into OUT/run_k, then
the trained avatar (rebuilt from its last checkpoint) and the textured fit mesh are rendered in camera k
and scored the same way against the real image with its background removed. Writes OUT/summary.json,
OUT/summary.md and OUT/holdout_views.png (one row per held-out view: avatar | textured mesh | real).
Resumable: a run with eval/summary.json is not trained again. OUT must be outside the repository
(outputs from real frames are never committed).

    OMP_NUM_THREADS=1 nice -n 10 python benchmarks/agam_real_frame0.py --out /tmp/agam_real_frame0 [--steps 150]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import torch

REPO = Path(__file__).resolve().parents[1]


def train_run(out: Path, k: int, capture: Path, steps: int, extra) -> float:
    """Train / resume run k (held-out camera k); returns its wall seconds (0 when already done)."""
    run = out / f"run_{k}"
    if (run / "eval" / "summary.json").is_file():
        return 0.0
    cmd = [str(Path(sys.executable).parent / "moremouse-train"), "experiment=agam_real_frame0", f"holdout_camera={k}",
           f"hydra.run.dir={run}", f"avatar_data.root={capture}", f"trainer.max_steps={steps}",
           f"trainer.val_check_interval={steps}", f"checkpoint.every_n_steps={steps}", *extra]
    last = run / "checkpoints" / "last.ckpt"
    if last.is_file():
        cmd.append(f"ckpt_path={last}")
    t0 = time.perf_counter()
    with open(out / f"run_{k}.log", "a") as log:
        rc = subprocess.call(cmd, stdout=log, stderr=subprocess.STDOUT, cwd=str(REPO))
    if rc != 0:
        raise SystemExit(f"error: run {k} failed (exit {rc}); see {out / f'run_{k}.log'}")
    return time.perf_counter() - t0


def baked_reference(seq, k: int) -> dict:
    """The fit mesh with a texture baked from the 5 training views only (no view k), rendered in view k."""
    from moremouse.avatar.real_frame import bake_texture, fit_mesh, masked_ground_truth, render_textured_mesh

    train = [i for i in range(len(seq.cameras)) if i != k]
    gt, mask = masked_ground_truth(seq, train)
    mesh = fit_mesh()
    tex = bake_texture(mesh, seq.cameras[train], gt, mask)
    return render_textured_mesh(seq.cameras[[k]], texture=tex, mesh=mesh)


def score_run(out: Path, k: int, seq, mesh_all) -> dict:
    """Avatar, textured-mesh and baked-texture figures in camera k, plus the picture row."""
    from moremouse.avatar.real_frame import masked_ground_truth, render_avatar_views, score_holdout
    from moremouse.avatar.system import load_avatar

    run = out / f"run_{k}"
    avatar = load_avatar(run / "checkpoints" / "last.ckpt")
    gt, mask = masked_ground_truth(seq, [k])
    av = render_avatar_views(avatar, seq, [k])
    mesh = {"rgb": mesh_all["rgb"][k:k + 1], "mask": mesh_all["mask"][k:k + 1]}
    baked = baked_reference(seq, k)
    train_eval = json.loads((run / "eval" / "summary.json").read_text())["groups"].get("novel_view")
    return {"camera": seq.cameras.names[k], "holdout_index": k, "avatar": score_holdout(av, gt, mask)[0],
            "textured_mesh": score_holdout(mesh, gt, mask)[0], "baked_5view_mesh": score_holdout(baked, gt, mask)[0],
            "train_command_eval": train_eval,
            "gaussians": avatar.num_gaussians, "_row": (av["rgb"][0], mesh["rgb"][0], gt[0])}


def write_report(out: Path, rows, meta) -> None:
    from moremouse.avatar.real_frame import comparison_picture
    from moremouse.utils.paths import atomic_path

    comparison_picture([r.pop("_row") for r in rows], out / "holdout_views.png")
    mean = {m: {k: round(sum(r[m][k] for r in rows) / len(rows), 4) for k in ("psnr", "ssim", "iou")}
            for m in ("avatar", "textured_mesh", "baked_5view_mesh")}
    beats = {k: sum(r["avatar"][k] > r["textured_mesh"][k] for r in rows) for k in ("psnr", "ssim", "iou")}
    beats_baked = {k: sum(r["avatar"][k] > r["baked_5view_mesh"][k] for r in rows) for k in ("psnr", "ssim")}
    summary = {**meta, "views": rows, "mean": mean, "avatar_better_in_views": beats,
               "avatar_better_than_baked_in_views": beats_baked}
    with atomic_path(out / "summary.json") as tmp:
        tmp.write_text(json.dumps(summary, indent=2))
    lines = ["# AGAM on real frame 0: held-out view vs the textured MAMMAL mesh", "",
             f"{meta['steps']} steps, {meta['size']}; PSNR / SSIM on the mask's bounding box, IoU of opacity > 0.5. "
             "Masks are the fit mesh's projection (the mesh's IoU is ~1 by construction). Mesh: the real UV texture; "
             "baked: the same mesh with a texture baked here from the 5 training views only.", "",
             "| held-out | avatar PSNR | mesh PSNR | baked PSNR | avatar SSIM | mesh SSIM | baked SSIM | avatar IoU | mesh IoU |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in rows + [{"camera": "mean", **mean}]:
        a, m, b = r["avatar"], r["textured_mesh"], r["baked_5view_mesh"]
        lines.append(f"| {r['camera']} | {a['psnr']:.2f} | {m['psnr']:.2f} | {b['psnr']:.2f} | {a['ssim']:.3f} | "
                     f"{m['ssim']:.3f} | {b['ssim']:.3f} | {a['iou']:.3f} | {m['iou']:.3f} |")
    lines += ["", f"avatar better than the textured mesh in (of {len(rows)} views): "
              + ", ".join(f"{k} {v}" for k, v in beats.items()),
              "avatar better than the baked mesh in: " + ", ".join(f"{k} {v}" for k, v in beats_baked.items())]
    with atomic_path(out / "summary.md") as tmp:
        tmp.write_text("\n".join(lines) + "\n")


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out", required=True, help="output folder (outside the repository)")
    p.add_argument("--steps", type=int, default=150, help="training steps per run (the config's max_steps)")
    p.add_argument("--size", default="160x142", help="WIDTHxHEIGHT of the capture (1/4 of 640x569 by default)")
    p.add_argument("--views", default="0,1,2,3,4,5", help="held-out cameras to run")
    p.add_argument("overrides", nargs="*", help="extra moremouse-train overrides for every run")
    a = p.parse_args(argv)
    out = Path(a.out).expanduser().resolve()
    if REPO in [out, *out.parents]:
        raise SystemExit(f"error: --out {out} is inside the repository; outputs from real frames stay outside it")
    out.mkdir(parents=True, exist_ok=True)
    torch.set_num_threads(int(os.environ.get("OMP_NUM_THREADS", "1")))
    from moremouse.capture.loader import CaptureSequence
    from moremouse.capture.real_pose import import_frame0_with_pose, parse_size
    from moremouse.avatar.real_frame import render_textured_mesh
    from moremouse.utils.paths import cache_dir

    w, h = parse_size(a.size)
    capture, fit = import_frame0_with_pose(cache_dir("data") / f"capture-real-frame0-{w}x{h}", size=(w, h))
    seq = CaptureSequence(capture)
    mesh_all = render_textured_mesh(seq.cameras)
    rows, times = [], {}
    for k in [int(v) for v in a.views.split(",")]:
        times[k] = round(train_run(out, k, capture, a.steps, a.overrides), 1)
        rows.append(score_run(out, k, seq, mesh_all))
        print(f"view {k}: avatar {rows[-1]['avatar']} | mesh {rows[-1]['textured_mesh']} | baked "
              f"{rows[-1]['baked_5view_mesh']} ({times[k]} s)", flush=True)
    meta = {"steps": a.steps, "size": f"{w}x{h}", "capture": str(capture), "fit_residual_mm": fit["residual_mm"],
            "train_seconds": times, "overrides": a.overrides}
    write_report(out, rows, meta)
    print((out / "summary.md").read_text())


if __name__ == "__main__":
    main()
