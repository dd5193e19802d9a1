"""Package a moremouse-train run's final network as released weights (issue #19 §5).

    python scripts/release_weights.py RUN_DIR [--name moremouse_tiny] [--command "make train"]

Writes ``src/moremouse/weights/released/<name>.pt`` (weights only: the model config and the
network's ``net.*`` state dict in float32, loadable with ``torch.load(weights_only=True)`` and by
``moremouse-reconstruct`` / ``moremouse-eval`` like any training checkpoint) and ``<name>.json``
(the run's full config, the command, the commit, the sha256 of the ``.pt``, and the held-out
figures of the run's ``eval/summary.json``). The final stage is ``RUN/stage2/checkpoints/last.ckpt``
when the run has one, else ``RUN/checkpoints/last.ckpt``. Refuses a file over 10 MB. The JSON
summary is the last line printed.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

import torch
import yaml

REPO = Path(__file__).resolve().parents[1]
MAX_BYTES = 10 * 1024 * 1024


def final_checkpoint(run: Path) -> Path:
    for p in (run / "stage2" / "checkpoints" / "last.ckpt", run / "checkpoints" / "last.ckpt"):
        if p.is_file():
            return p
    raise SystemExit(f"error: {run} has no stage2/checkpoints/last.ckpt or checkpoints/last.ckpt")


def default_data_root() -> Path:
    """The embedded default's dense-view set (generated on first use)."""
    from moremouse.data.datamodule import DenseViewDataModule
    from hydra import compose, initialize_config_dir

    from moremouse.configs import register_resolvers

    register_resolvers()
    with initialize_config_dir(str(REPO / "src" / "moremouse" / "configs"), version_base=None):
        cfg = compose("train", overrides=["experiment=full"])
    dm = DenseViewDataModule.from_config(cfg, progress=False)
    dm.prepare_data()
    return dm.root


def main(argv=None) -> int:
    from moremouse.utils.checkpoint import load_training_checkpoint
    from moremouse.utils.paths import atomic_path
    from moremouse.weights import RELEASE_DIR, sha256

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("run", type=Path)
    ap.add_argument("--name", default="moremouse_tiny")
    ap.add_argument("--command", default="moremouse-train experiment=full",
                    help="the command that trained the run (recorded in the card)")
    ap.add_argument("--commit", default=None,
                    help="the commit the run was trained at (default: HEAD; recorded in the card)")
    ap.add_argument("--data-root", type=Path, default=None,
                    help="the embedded default's dense-view set for the check figures (default: the run's dataset)")
    args = ap.parse_args(argv)
    ckpt_path = final_checkpoint(args.run)
    ckpt = load_training_checkpoint(ckpt_path)
    state = {k: v.float().contiguous() for k, v in ckpt["state_dict"].items() if k.startswith("net.")}
    release = {"hyper_parameters": {"model": ckpt["hyper_parameters"]["model"]}, "state_dict": state}
    RELEASE_DIR.mkdir(parents=True, exist_ok=True)
    out = RELEASE_DIR / f"{args.name}.pt"
    with atomic_path(out) as tmp:
        torch.save(release, tmp)
        if Path(tmp).stat().st_size > MAX_BYTES:
            raise SystemExit(f"error: {Path(tmp).stat().st_size} bytes is over the 10 MB limit of released weights")
    summary_path = args.run / "eval" / "summary.json"
    figures = json.loads(summary_path.read_text()) if summary_path.is_file() else None
    config_path = args.run / ".hydra" / "config.yaml"
    commit = subprocess.run(["git", "-C", str(REPO), "rev-parse", args.commit or "HEAD"], capture_output=True,
                            text=True).stdout.strip()
    dirty = None if args.commit else bool(subprocess.run(
        ["git", "-C", str(REPO), "status", "--porcelain", "--untracked-files=no"], capture_output=True,
        text=True).stdout.strip())
    from moremouse.evaluation.release import release_check_figures

    data_root = args.data_root or default_data_root()
    check = release_check_figures(str(out), str(data_root))
    info = {"name": args.name, "file": out.name, "sha256": sha256(out), "bytes": out.stat().st_size,
            "command": args.command, "commit": commit, "commit_dirty": dirty,
            "released_at": subprocess.run(["git", "-C", str(REPO), "rev-parse", "HEAD"], capture_output=True,
                                          text=True).stdout.strip(),
            "source_checkpoint": str(ckpt_path.relative_to(args.run)), "global_step": ckpt.get("global_step"),
            "config": yaml.safe_load(config_path.read_text()) if config_path.is_file() else None,
            "check": check, "heldout": figures}
    with atomic_path(RELEASE_DIR / f"{args.name}.json") as tmp:
        Path(tmp).write_text(json.dumps(info, indent=1, default=str))
    print(json.dumps({k: info[k] for k in ("name", "file", "sha256", "bytes", "commit", "global_step")}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
