"""Package a ``moremouse-train-pose`` run's estimator as released weights (issue #20).

    python scripts/release_pose_weights.py RUN_DIR [--name moremouse_pose_tiny] [--command "..."] [--commit C]

Writes ``src/moremouse/weights/released/<name>.pt`` (the run's ``pose_estimator.pt`` with its float
tensors stored in float16 — the estimator loads them into float32 parameters — refused over 10 MB)
and ``<name>.json`` (the checkpoint's hyper-parameters, the command, the commit, the sha256, the
run's ``pose_eval.json`` summaries and a check figure recomputed from the released file, which
``tests/test_released_weights.py`` reproduces). The JSON summary is the last line printed.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

import torch

REPO = Path(__file__).resolve().parents[1]
MAX_BYTES = 10 * 1024 * 1024


def main(argv=None) -> int:
    from moremouse.evaluation.release import pose_check_figures
    from moremouse.pose.checkpoint import POSE_FORMAT
    from moremouse.utils.checkpoint import load_torch_file
    from moremouse.utils.paths import atomic_path
    from moremouse.weights import POSE_DEFAULT, RELEASE_DIR, sha256

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("run", type=Path)
    ap.add_argument("--name", default=POSE_DEFAULT)
    ap.add_argument("--command", default="moremouse-train-pose")
    ap.add_argument("--commit", default=None, help="the commit the run was trained at (default: HEAD)")
    args = ap.parse_args(argv)
    src = args.run / "pose_estimator.pt"
    ckpt = load_torch_file(src, "pose-estimator checkpoint")
    if ckpt.get("format") != POSE_FORMAT:
        raise SystemExit(f"error: {src} is not a pose-estimator checkpoint")
    state = {k: (v.half() if v.is_floating_point() else v).contiguous() for k, v in ckpt["state_dict"].items()}
    out = RELEASE_DIR / f"{args.name}.pt"
    with atomic_path(out) as tmp:
        torch.save({**ckpt, "state_dict": state}, tmp)
        if Path(tmp).stat().st_size > MAX_BYTES:
            raise SystemExit(f"error: {Path(tmp).stat().st_size} bytes is over the 10 MB limit of released weights")
    ev = args.run / "pose_eval.json"
    figures = json.loads(ev.read_text()) if ev.is_file() else None
    heldout = None if figures is None else {k: {"n_views": b["n_views"], "summary": b["summary"],
                                                "silhouette_fit_subset": (b.get("silhouette_fit_subset") or {}).get("summary")}
                                            for k, b in figures.items()}
    git = ["git", "-C", str(REPO)]
    commit = subprocess.run([*git, "rev-parse", args.commit or "HEAD"], capture_output=True, text=True).stdout.strip()
    info = {"name": args.name, "file": out.name, "sha256": sha256(out), "bytes": out.stat().st_size,
            "command": args.command, "commit": commit,
            "released_at": subprocess.run([*git, "rev-parse", "HEAD"], capture_output=True, text=True).stdout.strip(),
            "config": ckpt["hyper_parameters"], "check": pose_check_figures(str(out)), "heldout": heldout}
    with atomic_path(RELEASE_DIR / f"{args.name}.json") as tmp:
        Path(tmp).write_text(json.dumps(info, indent=1, default=float))
    print(json.dumps({k: info[k] for k in ("name", "file", "sha256", "bytes", "commit", "check")}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
