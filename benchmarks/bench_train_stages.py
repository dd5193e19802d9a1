"""Benchmark ``moremouse-train`` end to end: both stages and the final evaluation, wall time each.

    python benchmarks/bench_train_stages.py [--experiment full] [--out /tmp/bench_train] [extra overrides...]

Runs the real command in a fresh run folder (the dense-view dataset comes from the user cache when
it exists; its preparation is timed separately), reads the ``[train]`` line the command prints
(stage-1 / stage-2 seconds) and times the evaluation as the rest. The load average before and after
is recorded: other processes on a 2-core box slow every figure. Prints one JSON object last.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--experiment", default="full")
    ap.add_argument("--out", default="/tmp/bench_train_stages")
    ap.add_argument("overrides", nargs="*")
    args = ap.parse_args()
    out = Path(args.out)
    if out.exists():
        shutil.rmtree(out)
    cmd = [sys.executable, "-m", "moremouse.cli.train", f"experiment={args.experiment}", f"hydra.run.dir={out}",
           *args.overrides]
    load0 = os.getloadavg()
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        print(proc.stderr[-3000:], file=sys.stderr)
        raise SystemExit(f"moremouse-train failed with exit status {proc.returncode}")
    stages = dict(re.findall(r"(stage\d_s)=([\d.]+)", proc.stdout))
    evals = {m: float(v) for m, v in re.findall(r"\[eval\] (\w+): psnr=([\d.]+)", proc.stdout)}
    res = {"experiment": args.experiment, "overrides": args.overrides, "wall_s": round(wall, 1),
           **{k: float(v) for k, v in stages.items()},
           "psnr": evals, "loadavg_1min_before": round(load0[0], 2), "loadavg_1min_after": round(os.getloadavg()[0], 2),
           "threads": os.environ.get("OMP_NUM_THREADS", "default")}
    trained = sum(v for k, v in res.items() if k.startswith("stage"))
    res["data_and_eval_s"] = round(wall - trained, 1)
    if "stage2_s" in res:
        res["stage2_share"] = round(res["stage2_s"] / wall, 3)
    print(f"{args.experiment}: {wall / 60:.1f} min wall; stages {stages}; evaluation + data + start-up "
          f"{res['data_and_eval_s']:.0f} s")
    print(json.dumps(res))


if __name__ == "__main__":
    main()
