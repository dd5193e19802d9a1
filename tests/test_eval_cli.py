"""`moremouse-eval` on a smoke checkpoint and the template baseline."""

import csv
import os
import subprocess
import sys

import pytest

pytestmark = pytest.mark.slow

SMOKE_DATA = ["data.generation.num_frames=12", "data.generation.resolution=32", "data.generation.train.max_frames=2",
              "data.generation.train.sets_per_frame=1", "data.generation.train.views_per_scene=4",
              "data.generation.eval.max_frames=2", "data.generation.scenes_per_shard=2", "eval.hull_resolution=24"]


def test_eval_template_only(tmp_path, shared_cache):
    env = dict(os.environ, MOREMOUSE_CACHE=str(shared_cache))  # same data config as experiment=smoke
    r = subprocess.run([sys.executable, "-m", "moremouse.cli.evaluate", *SMOKE_DATA, f"out={tmp_path / 'ev'}",
                        "real.max_items=2", "real.resolution=32", f"hydra.run.dir={tmp_path / 'h'}"],
                       capture_output=True, text=True, env=env, timeout=900)
    assert r.returncode == 0, r.stderr[-3000:]
    rows = list(csv.DictReader(open(tmp_path / "ev" / "results.csv")))
    assert [row["method"] for row in rows] == ["template", "mean_target", "retrieval", "retrieval_oracle",
                                               "silhouette_fit"]
    for row in rows:
        assert float(row["psnr"]) > 10 and 0 < float(row["iou"]) <= 1
    # input-blind references by design (and the oracle) get no input controls; silhouette_fit and retrieval read
    # their masks, so they do
    views = {row["method"] for row in csv.DictReader(open(tmp_path / "ev" / "per_view.csv"))}
    assert views == {"template", "mean_target", "retrieval_oracle", "silhouette_fit", "silhouette_fit@blank",
                     "silhouette_fit@shuffled", "retrieval", "retrieval@blank", "retrieval@shuffled"}
    assert (tmp_path / "ev" / "results.png").is_file() and (tmp_path / "ev" / "results.md").is_file()
    tables = (tmp_path / "ev" / "tables.md").read_text()
    assert "## synthetic: measured here" in tables and "cited from the paper" in tables
    assert "Upstream methods" in tables  # registered upstream plug-ins with their status, or how to install them
    from moremouse.utils.paths import assets_dir

    if assets_dir() is None:  # no real assets: the real set is skipped with one warning
        assert "real-data evaluation skipped" in r.stdout + r.stderr, (r.stdout[-2000:], r.stderr[-2000:])
        assert not (tmp_path / "ev" / "real").exists()
        return
    real = list(csv.DictReader(open(tmp_path / "ev" / "real" / "results.csv")))
    # the oracle needs the synthetic set's ground truth: the real set runs without it (one warning)
    assert [row["method"] for row in real] == ["template", "mean_target", "retrieval", "silhouette_fit"]
    assert "real-data evaluation without retrieval_oracle" in r.stdout + r.stderr
    assert all(0 < float(row["iou"]) <= 1 for row in real)
    assert "## real: measured here" in tables and "Table A1" in tables
    assert (tmp_path / "ev" / "real" / "qualitative.png").is_file()


def test_eval_needs_methods(tmp_path):
    env = dict(os.environ, MOREMOUSE_CACHE=str(tmp_path / "cache"))
    r = subprocess.run([sys.executable, "-m", "moremouse.cli.evaluate", "~methods", f"hydra.run.dir={tmp_path / 'h'}"],
                       capture_output=True, text=True, env=env)
    assert r.returncode == 2 and "nothing to evaluate" in r.stderr
