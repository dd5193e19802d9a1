"""Re-run the bad outcomes of issue #22's hardening probe and print a JSON count of clean / bad cases.

    OMP_NUM_THREADS=1 python scripts/hardening_probe.py            # all cases (a few minutes on 2 CPU cores)
    OMP_NUM_THREADS=1 python scripts/hardening_probe.py 5 6 7 8    # only these issue items

A case is *clean* when the command does what docs/reliability.md promises: a user error ends in exit
status 2 with exactly one ``error:`` line and no traceback, before any work, and nothing of the
user's (a file, another run's folder or partial frames) is lost or changed. Each case runs the real
console scripts in a fresh temp folder with its own cache; the concurrent cases pause the first run
(SIGSTOP) once it holds its output folder, so the two runs surely overlap. The checkpoint is a
random-init tiny model (its meshes may be empty: no case needs a good reconstruction).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Callable, Dict, List, Optional, Tuple

import numpy as np

Case = Callable[[Path], Tuple[bool, str]]
CASES: Dict[str, Tuple[int, Case]] = {}


def case(item: int, name: str):
    def deco(fn: Case) -> Case:
        CASES[name] = (item, fn)
        return fn
    return deco


def cli(tmp: Path, command: str, *args: str, wait: bool = True):
    env = dict(os.environ, OMP_NUM_THREADS="1", MOREMOUSE_CACHE=str(tmp / "cache"))
    env.pop("HYDRA_FULL_ERROR", None)
    cmd = [sys.executable, "-c", f"from moremouse.cli.{command} import main; main()", *args]
    if not wait:
        return subprocess.Popen(cmd, cwd=tmp, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    return subprocess.run(cmd, cwd=tmp, env=env, capture_output=True, text=True, timeout=600)


def one_line(r, *parts: str) -> Tuple[bool, str]:
    """Clean when: exit status 2, one ``error:`` line holding every part, no traceback."""
    lines = [ln for ln in r.stderr.splitlines() if ln.startswith("error:")]
    ok = r.returncode == 2 and len(lines) == 1 and "Traceback" not in r.stderr and all(p in lines[0] for p in parts)
    return ok, lines[0] if lines else f"rc {r.returncode}: {r.stderr.strip().splitlines()[-1:] or ''}"


def tiny_ckpt(tmp: Path) -> Path:
    """A random-init tiny checkpoint in ``tmp/run`` (made once per case folder)."""
    path = tmp / "run" / "checkpoints" / "last.ckpt"
    if path.is_file():
        return path
    import torch
    from omegaconf import OmegaConf

    import moremouse.configs
    from moremouse.models import MoReMouseNet

    cfg = OmegaConf.load(Path(moremouse.configs.__file__).parent / "model" / "tiny.yaml")
    torch.manual_seed(0)
    net = MoReMouseNet.from_config(cfg)
    path.parent.mkdir(parents=True)
    torch.save({"hyper_parameters": {"model": OmegaConf.to_container(cfg)},
                "state_dict": {f"net.{k}": v for k, v in net.state_dict().items()}}, path)
    return path


def photo(tmp: Path, name: str = "photo.png") -> Path:
    from PIL import Image

    yy, xx = np.mgrid[:90, :120]
    img = np.full((90, 120, 3), 225, np.uint8)
    img[((xx - 60) / 30) ** 2 + ((yy - 45) / 18) ** 2 < 1] = (40, 34, 30)
    Image.fromarray(img).save(tmp / name)
    return tmp / name


def calibration(tmp: Path, spoil: str) -> Path:
    import torch

    from moremouse.cameras import Cameras
    from moremouse.cameras.rigs import look_at

    R, t = look_at(torch.tensor([[400.0, -300.0, 250.0]]), torch.tensor([0.0, 0.0, 30.0]))
    K = torch.tensor([[[900.0, 0, 320], [0, 900.0, 240], [0, 0, 1]]])
    if spoil == "nan":
        K[0, 0, 0] = float("nan")
    else:
        K[0, 2, 2] = 0.0
    path = tmp / f"cameras_{spoil}.json"
    Cameras(K, R, t, 120, 90, None, ["cam0"]).save(str(path))
    return path


R_FAST = ["progress=false", "mesh.resolution=24", "mesh.coarse=8", "views.resolution=16"]


def reconstruct(tmp: Path, *args: str, wait: bool = True):
    hydra_dir = tmp / f"h{time.monotonic_ns()}"
    return cli(tmp, "reconstruct", f"ckpt_path={tiny_ckpt(tmp)}", *R_FAST, f"hydra.run.dir={hydra_dir}", *args,
               wait=wait)


def overlap(tmp: Path, out: Path, start_first: Callable[[], subprocess.Popen], second: Callable[[], object],
            inspect: Optional[Callable[[subprocess.Popen], None]] = None):
    """Start the first run, pause it once it holds ``out`` (its lock names it), run the second, stop the first."""
    first = start_first()
    try:
        deadline = time.time() + 300
        while not ((out / ".lock").is_file() and f"pid {first.pid} " in (out / ".lock").read_text()):
            if first.poll() is not None or time.time() > deadline:
                return None, first
            time.sleep(0.05)
        first.send_signal(signal.SIGSTOP)
        if inspect is not None:
            inspect(first)
        return second(), first
    finally:
        first.send_signal(signal.SIGCONT)
        first.kill()
        first.wait()


# -- 1, 2: calibrations --------------------------------------------------------------------------------
@case(1, "reconstruct with a NaN K")
def _(tmp):
    r = reconstruct(tmp, f"input={photo(tmp)}", f"out={tmp / 'out'}", f"camera.calibration={calibration(tmp, 'nan')}",
                    "camera.view=cam0")
    ok, line = one_line(r, "K is not finite")
    return ok and not (tmp / "out").exists(), line


@case(1, "capture with a NaN K")
def _(tmp):
    r = cli(tmp, "capture", f"out={tmp / 'cap'}", f"calibration={calibration(tmp, 'nan')}", "num_frames=2",
            "image_size=32", "progress=false", f"hydra.run.dir={tmp / 'h'}")
    ok, line = one_line(r, "K is not finite")
    return ok and not (tmp / "cap" / "capture.json").exists(), line


@case(2, "reconstruct with a singular K")
def _(tmp):
    r = reconstruct(tmp, f"input={photo(tmp)}", f"out={tmp / 'out'}",
                    f"camera.calibration={calibration(tmp, 'singular')}", "camera.view=cam0")
    return one_line(r, "K is singular")


# -- 3: fit-mesh outputs before the fit ----------------------------------------------------------------
def _fit_target(tmp: Path) -> Path:
    from moremouse.registry import build

    body = build("body", "procedural", resolution=2.8)
    v, f = body.rest_vertices.numpy(), body.faces.numpy()
    mesh = tmp / "target.obj"
    mesh.write_text("\n".join([f"v {a:.5f} {b:.5f} {c:.5f}" for a, b, c in v] +
                              [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in f]) + "\n")
    return mesh


@case(3, "fit-mesh into an unwritable out")
def _(tmp):
    bad = "/sys/moremouse-probe/psi.npz" if os.geteuid() == 0 else str(tmp / "ro" / "psi.npz")
    if os.geteuid() != 0:
        (tmp / "ro").mkdir()
        (tmp / "ro").chmod(0o555)
    t0 = time.time()
    r = cli(tmp, "fit_mesh", f"mesh={_fit_target(tmp)}", f"out={bad}", "body=procedural", "body.resolution=2.8",
            f"hydra.run.dir={tmp / 'h'}")
    ok, line = one_line(r, "not writable")
    return ok, f"{line} ({time.time() - t0:.1f} s)"


@case(3, "fit-mesh over an existing out")
def _(tmp):
    (tmp / "psi.npz").write_bytes(b"earlier result")
    r = cli(tmp, "fit_mesh", f"mesh={_fit_target(tmp)}", f"out={tmp / 'psi.npz'}", "body=procedural",
            "body.resolution=2.8", f"hydra.run.dir={tmp / 'h'}")
    ok, line = one_line(r, "already exists")
    return ok and (tmp / "psi.npz").read_bytes() == b"earlier result", line


# -- 4: segmenter determinism ---------------------------------------------------------------------------
@case(4, "GrabCut mask independent of the frames before")
def _(tmp):
    import cv2

    from moremouse.reconstruct.masks import build_segmenter

    rng = np.random.default_rng(1)
    h, w = 120, 160
    yy, xx = np.mgrid[:h, :w]
    floor = rng.choice(np.array([[215, 210, 200], [190, 185, 180], [230, 228, 220], [170, 160, 150]]), size=(h, w))
    floor = floor + rng.normal(0, 18, (h, w, 3))
    fur = rng.choice(np.array([[50, 45, 40], [90, 80, 70], [30, 28, 26], [120, 100, 90]]), size=(h, w))
    fur = fur + rng.normal(0, 20, (h, w, 3))
    a = np.clip((1.3 - ((xx - 80) / 34) ** 2 - ((yy - 62) / 20) ** 2) / 0.6, 0, 1)[..., None]
    img = (floor * (1 - a) + fur * a).clip(0, 255).astype(np.uint8)
    seg, masks = build_segmenter("grabcut", {}), []
    for state in (1, 7920, 15839, 23758):
        cv2.setRNGSeed(state)
        masks.append(seg(img))
    diff = [int((masks[0] != m).sum()) for m in masks]
    return not any(diff), f"pixels differing from the first mask: {diff}"


# -- 5, 6, 7: concurrency -------------------------------------------------------------------------------
@case(5, "two moremouse-eval into one out")
def _(tmp):
    out = tmp / "ev"
    args = [f"out={out}", "methods={template: {name: template}}", "real.enabled=false",
            "data.generation.num_frames=12", "data.generation.resolution=32", "data.generation.train.max_frames=2",
            "data.generation.eval.max_frames=2", "eval.max_scenes=1"]
    r, _ = overlap(tmp, out, lambda: cli(tmp, "evaluate", *args, f"hydra.run.dir={tmp / 'h1'}", wait=False),
                   lambda: cli(tmp, "evaluate", *args, f"hydra.run.dir={tmp / 'h2'}"))
    if r is None:
        return False, "the first run never took the folder"
    return one_line(r, "in use by another moremouse-eval")


def _frames(tmp: Path, n: int = 3) -> Path:
    src = tmp / "frames"
    src.mkdir(exist_ok=True)
    for k in range(n):
        photo(src, f"f{k}.png")
    return src


@case(6, "two moremouse-reconstruct into one out")
def _(tmp):
    src, out = _frames(tmp), tmp / "out"
    r, _ = overlap(tmp, out, lambda: reconstruct(tmp, f"input={src}", f"out={out}", wait=False),
                   lambda: reconstruct(tmp, f"input={src}", f"out={out}"))
    return (False, "the first run never took the folder") if r is None else one_line(
        r, "in use by another moremouse-reconstruct")


@case(7, "a second reconstruct keeps the first's partial frame")
def _(tmp):
    src, out = _frames(tmp), tmp / "out"
    made: List[Path] = []

    def partial_of(first):
        p = out / f".f9.partial-{first.pid}"
        if not p.exists():
            p.mkdir()
        made.append(p)

    r, _ = overlap(tmp, out, lambda: reconstruct(tmp, f"input={src}", f"out={out}", wait=False),
                   lambda: reconstruct(tmp, f"input={src}", f"out={out}"), inspect=partial_of)
    if r is None:
        return False, "the first run never took the folder"
    kept = bool(made) and made[0].is_dir()
    return kept and r.returncode == 2, f"partial folder {'kept' if kept else 'REMOVED'}; second run rc {r.returncode}"


# -- 8: code under hydra. ------------------------------------------------------------------------------
@case(8, "hydra.callbacks builtins.open (train)")
def _(tmp):
    (tmp / "F").write_text("precious")
    r = cli(tmp, "train", "experiment=smoke", "final_eval=false", "+hydra.callbacks.x._target_=builtins.open",
            f"+hydra.callbacks.x.file={tmp / 'F'}", "+hydra.callbacks.x.mode=w", f"hydra.run.dir={tmp / 'h'}")
    ok, line = one_line(r, "_target_")
    return ok and (tmp / "F").read_text() == "precious", line


@case(8, "hydra.callbacks os.makedirs (reconstruct)")
def _(tmp):
    r = cli(tmp, "reconstruct", "input=x.png", "+hydra.callbacks.x._target_=os.makedirs",
            f"+hydra.callbacks.x.name={tmp / 'made'}", f"hydra.run.dir={tmp / 'h'}")
    ok, line = one_line(r, "_target_")
    return ok and not (tmp / "made").exists(), line


@case(8, "a shared config file with a callback")
def _(tmp):
    shared = tmp / "cfgs" / "shared"
    shared.mkdir(parents=True)
    (shared / "colleague.yaml").write_text("# @package _global_\nhydra:\n  callbacks:\n    x:\n"
                                          f"      _target_: os.makedirs\n      name: {tmp / 'made'}\n")
    r = cli(tmp, "evaluate", f"--config-dir={tmp / 'cfgs'}", "+shared=colleague", f"hydra.run.dir={tmp / 'h'}")
    ok, line = one_line(r, "_target_")
    return ok and not (tmp / "made").exists(), line


# -- 9-15: one line naming the key and the allowed range, before any work -------------------------------
def _train(tmp: Path, override: str, *parts: str):
    r = cli(tmp, "train", "experiment=smoke", "final_eval=false", override, f"hydra.run.dir={tmp / 'h'}")
    ok, line = one_line(r, *parts)
    return ok and not (tmp / "cache" / "data").exists(), line


for _item, _override, _part in [(9, "trainer.max_steps=-1", "trainer.max_steps"),
                                (10, "data.generation.resolution=100000000", "<= 8192"),
                                (11, "model.encoder.dim=0", "model.encoder.dim"),
                                (11, "model.field.width=-8", "model.field.width"),
                                (11, "model.decoder.num_layers=nan", "model.decoder.num_layers"),
                                (12, "~model", "model")]:
    case(_item, f"train {_override}")(lambda tmp, o=_override, p=_part: _train(tmp, o, p))


@case(13, "reconstruct device=tpu")
def _(tmp):
    return one_line(reconstruct(tmp, f"input={photo(tmp)}", f"out={tmp / 'out'}", "device=tpu"), "device")


@case(13, "reconstruct camera.elevation_deg=inf")
def _(tmp):
    return one_line(reconstruct(tmp, f"input={photo(tmp)}", f"out={tmp / 'out'}", "camera.elevation_deg=inf"),
                    "camera.elevation_deg", "<= 90")


@case(14, "embed dim=0")
def _(tmp):
    t0 = time.time()
    r = cli(tmp, "embed", f"out={tmp / 'e.npz'}", "dim=0", f"hydra.run.dir={tmp / 'h'}")
    ok, line = one_line(r, "dim must be an integer >= 1")
    return ok and not (tmp / "cache" / "embeddings").exists(), f"{line} ({time.time() - t0:.1f} s)"


@case(15, "reconstruct out=FILE")
def _(tmp):
    (tmp / "f").write_text("x")
    return one_line(reconstruct(tmp, f"input={photo(tmp)}", f"out={tmp / 'f'}"), "not writable")


@case(15, "eval out=FILE")
def _(tmp):
    (tmp / "f").write_text("x")
    return one_line(cli(tmp, "evaluate", f"out={tmp / 'f'}", f"hydra.run.dir={tmp / 'h'}"), "not writable")


@case(15, "train hydra.run.dir=FILE")
def _(tmp):
    (tmp / "f").write_text("x")
    return one_line(cli(tmp, "train", "experiment=smoke", f"hydra.run.dir={tmp / 'f'}"), "not writable")


@case(15, "fit-mesh out=FOLDER.npz")
def _(tmp):
    (tmp / "d.npz").mkdir()
    r = cli(tmp, "fit_mesh", f"mesh={_fit_target(tmp)}", f"out={tmp / 'd.npz'}", "body=procedural",
            "body.resolution=2.8", f"hydra.run.dir={tmp / 'h'}")
    return one_line(r, "is a folder")


def main(argv: List[str]) -> int:
    items = {int(a) for a in argv}
    results = {}
    for name, (item, fn) in CASES.items():
        if items and item not in items:
            continue
        with tempfile.TemporaryDirectory(prefix="mm-probe-") as d:
            t0 = time.time()
            try:
                clean, detail = fn(Path(d))
            except Exception as exc:  # the probe itself failed: count it as bad, with the reason
                clean, detail = False, f"probe error {type(exc).__name__}: {exc}"
            results[name] = {"item": item, "clean": bool(clean), "detail": detail,
                             "seconds": round(time.time() - t0, 1)}
        print(f"[{'clean' if clean else 'BAD  '}] #{item} {name}: {detail}", file=sys.stderr, flush=True)
    summary = {"clean": sum(r["clean"] for r in results.values()), "bad": sum(not r["clean"] for r in results.values()),
               "items": sorted({r["item"] for r in results.values()}), "cases": results}
    print(json.dumps(summary, indent=1))
    return 0 if summary["bad"] == 0 else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
