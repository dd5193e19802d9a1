"""`moremouse-train-pose`: train a tiny estimator end to end, score a checkpoint, refuse bad config."""

import json
import os
import subprocess
import sys

import pytest

pytestmark = pytest.mark.slow

TINY = ["data.generation.num_frames=30", "bank.max_frames=3", "bank.views_per_frame=2", "bank.render_size=64",
        "eval.max_frames=2", "eval.sphere_views=1", "eval.silhouette_fit_every=0", "progress=false"]


def run_cli(tmp_path, *args, cache=None):
    env = dict(os.environ, OMP_NUM_THREADS="1", MOREMOUSE_CACHE=str(cache or tmp_path / "cache"))
    return subprocess.run([sys.executable, "-m", "moremouse.cli.train_pose", *args, f"hydra.run.dir={tmp_path / 'h'}"],
                          capture_output=True, text=True, env=env, timeout=900)


def test_train_pose_tiny_then_score_its_checkpoint(tmp_path, shared_cache):
    out = tmp_path / "run"
    r = run_cli(tmp_path, *TINY, "train.steps=4", "train.batch_size=4", "train.log_every=2", "estimator.width=8",
                "estimator.hidden=32", "estimator.num_bins=64", f"out={out}", cache=shared_cache)
    assert r.returncode == 0, r.stderr[-3000:]
    for name in ("pose_estimator.pt", "history.json", "pose_eval.json", "pose_eval.md"):
        assert (out / name).is_file(), name
    hist = json.loads((out / "history.json").read_text())
    assert [h["step"] for h in hist] == [2, 4] and "val_median_angle" in hist[-1]
    report = json.loads((out / "pose_eval.json").read_text())
    assert set(report) == {"eval4", "sphere"} and report["eval4"]["n_views"] == 8
    assert set(report["eval4"]["summary"]) == {"estimator", "retrieval"}
    assert "median angle" in r.stdout
    # score the checkpoint without training
    r2 = run_cli(tmp_path, *TINY, f"ckpt_path={out / 'pose_estimator.pt'}", f"out={tmp_path / 'score'}",
                 cache=shared_cache)
    assert r2.returncode == 0, r2.stderr[-3000:]
    again = json.loads((tmp_path / "score" / "pose_eval.json").read_text())
    a, b = again["eval4"]["summary"]["estimator"], report["eval4"]["summary"]["estimator"]
    assert a["median_angle_deg"] == pytest.approx(b["median_angle_deg"], abs=1e-3)
    assert a["mpjpe_raw_mm"]["all"] == pytest.approx(b["mpjpe_raw_mm"]["all"], abs=1e-3)


def test_train_pose_bad_config_is_one_line(tmp_path, shared_cache):
    r = run_cli(tmp_path, *TINY, "+train.stepz=3", f"out={tmp_path / 'x'}", cache=shared_cache)
    assert r.returncode == 2 and r.stderr.strip().splitlines()[-1].startswith("error:"), r.stderr[-2000:]
    assert "stepz" in r.stderr
    r = run_cli(tmp_path, *TINY, "estimator.inputs=depth", f"out={tmp_path / 'y'}", cache=shared_cache)
    assert r.returncode == 2 and "inputs" in r.stderr.strip().splitlines()[-1]
