"""`moremouse-train experiment=smoke` end to end, and resuming it from a checkpoint."""

import csv
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

pytestmark = pytest.mark.slow


def _train(tmp_path, run_dir, *overrides, cache=None):
    env = dict(os.environ, MOREMOUSE_CACHE=str(cache or tmp_path / "cache"))
    cmd = [sys.executable, "-m", "moremouse.cli.train", "experiment=smoke", f"hydra.run.dir={run_dir}", *overrides]
    r = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=tmp_path, timeout=900)
    assert r.returncode == 0, (r.stdout[-3000:], r.stderr[-3000:])
    return r


def _md_rows(md, header):
    """{first cell: other cells} of the first Markdown table after the line starting with ``header``."""
    lines = md[md.index(header):].splitlines()[2:]
    rows = {}
    for line in lines:
        if not line.startswith("|"):
            break
        cells = [c.strip() for c in line.strip("|").split("|")]
        rows[cells[0]] = cells[1:]
    return rows


def _cell(text):
    return float(text.strip("*"))


@pytest.fixture(scope="module")
def smoke_run(tmp_path_factory, shared_cache):
    tmp = tmp_path_factory.mktemp("train")
    run_dir = tmp / "run"
    _train(tmp, run_dir, cache=shared_cache)
    return tmp, run_dir


def test_outputs(smoke_run):
    _, run = smoke_run
    assert (run / "checkpoints" / "last.ckpt").is_file()
    rows = list(csv.DictReader(open(run / "csv" / "version_0" / "metrics.csv")))
    losses = {int(r["step"]): float(r["train/loss"]) for r in rows if r.get("train/loss")}
    assert sorted(losses) == [0, 1, 2] and all(0 < v < 10 for v in losses.values()), losses  # every step logged
    val = [float(r["val/psnr"]) for r in rows if r.get("val/psnr")]
    assert len(val) == 1 and val[0] > 5  # one validation (val_check_interval 2 of 3 steps)
    assert sorted(p.name for p in (run / "val_images").glob("*.png")) == ["val_step0000002.png"]
    assert sorted(p.name for p in (run / "stage2" / "val_images").glob("*.png")) == ["val_step0000002.png"]
    summary = json.loads((run / "eval" / "summary.json").read_text())
    assert {"psnr", "ssim", "lpips", "iou"} <= set(summary)
    assert summary["lpips"] is None and "alexnet" in summary["lpips_reason"].lower()
    assert summary["psnr"] > 0 and 0 <= summary["iou"] <= 1
    md = (run / "eval" / "summary.md").read_text()
    results = json.loads((run / "eval" / "all_methods.json").read_text())
    # the results table holds every method with the numbers of all_methods.json (not only its labels)
    table = _md_rows(md, "| Method | PSNR")
    # the main row uses the estimated input-camera orientation; the true camera is the ORACLE row
    assert list(table) == ["moremouse", "moremouse_given_camera", "moremouse_nerf", "template", "mean_target",
                           "retrieval", "retrieval_oracle"]
    for method, cells in table.items():
        assert abs(_cell(cells[0]) - results[method]["psnr"]) < 1e-3 and 0 <= _cell(cells[3]) <= 1, (method, cells)
    # the model is also scored with a blank and a shuffled input; the flags are booleans
    controls = _md_rows(md.split("## Input controls", 1)[1], "| Method | PSNR")
    assert list(controls) == ["real input", "blank input", "shuffled input"]
    assert abs(_cell(controls["real input"][0]) - results["moremouse"]["psnr"]) < 1e-3
    assert all(_cell(c[0]) > 0 for c in controls.values())
    assert set(summary["input_blind"]) == {"blank", "shuffled"}
    assert all(isinstance(v, bool) for v in summary["input_blind"].values())
    assert {"real_minus_control", "psnr", "iou"} <= set(summary["input_controls"]["blank"])
    views = {r["method"] for r in csv.DictReader(open(run / "eval" / "per_view.csv"))}
    assert views == {"moremouse", "moremouse@blank", "moremouse@shuffled", "moremouse_given_camera", "moremouse_nerf",
                     "template", "mean_target", "retrieval", "retrieval@blank", "retrieval@shuffled",
                     "retrieval_oracle"}
    # retrieval gets its controls too; it reads the mask only, which the blank control keeps
    assert set(results["retrieval"]["input_controls"]) == {"blank", "shuffled"}
    assert "ORACLE" in results["retrieval_oracle"]["label"] and "input_controls" not in results["retrieval_oracle"]


def test_checkpoint_loads_weights_only(smoke_run):
    _, run = smoke_run
    ckpt = torch.load(run / "checkpoints" / "last.ckpt", weights_only=True)
    assert ckpt["global_step"] == 3
    assert "moremouse_rng" in ckpt


def test_two_stages_write_both_and_resume_stage2(smoke_run, shared_cache):
    tmp, run = smoke_run
    s2 = run / "stage2"
    ckpt = torch.load(s2 / "checkpoints" / "last.ckpt", weights_only=True)
    assert ckpt["global_step"] == 2 and ckpt["hyper_parameters"]["model"]["renderer"]["name"] == "dmtet"
    overlap = json.loads((s2 / "init_overlap.json").read_text())
    assert {"iou_nerf_dmtet", "iou_nerf_gt", "iou_dmtet_gt"} <= set(overlap)
    results = json.loads((run / "eval" / "all_methods.json").read_text())
    assert {"moremouse", "moremouse_nerf"} <= set(results)
    assert "DMTet" in results["moremouse"]["label"] and "NeRF" in results["moremouse_nerf"]["label"]
    stage1 = (run / "checkpoints" / "last.ckpt").stat().st_mtime_ns
    # stage 2 resumes from its own checkpoint; stage 1 is not trained again
    _train(tmp, tmp / "ignored", f"ckpt_path={s2 / 'checkpoints' / 'last.ckpt'}", "stage2.trainer.max_steps=4",
           "final_eval=false", cache=shared_cache)
    assert torch.load(s2 / "checkpoints" / "last.ckpt", weights_only=True)["global_step"] == 4
    assert (run / "checkpoints" / "last.ckpt").stat().st_mtime_ns == stage1
    # continuing stage 1 under a started stage 2 is refused before any work
    env = dict(os.environ, MOREMOUSE_CACHE=str(shared_cache))
    r = subprocess.run([sys.executable, "-m", "moremouse.cli.train", "experiment=smoke",
                        f"ckpt_path={run / 'checkpoints' / 'last.ckpt'}", "trainer.max_steps=5"],
                       capture_output=True, text=True, env=env, cwd=tmp, timeout=900)
    assert r.returncode == 2 and "stage2=none" in r.stderr and "Traceback" not in r.stderr
    assert (run / "checkpoints" / "last.ckpt").stat().st_mtime_ns == stage1


def test_resume_continues_same_run(smoke_run, shared_cache):
    tmp, run = smoke_run
    _train(tmp, tmp / "ignored", f"ckpt_path={run / 'checkpoints' / 'last.ckpt'}", "trainer.max_steps=5",
           "stage2=none", "final_eval=false", cache=shared_cache)
    ckpt = torch.load(run / "checkpoints" / "last.ckpt", weights_only=True)
    assert ckpt["global_step"] == 5
    # the resumed run logs into the same run folder, next to (not over) the first part's metrics
    first = {int(r["step"]) for r in csv.DictReader(open(run / "csv" / "version_0" / "metrics.csv")) if r.get("train/loss")}
    second = {int(r["step"]) for r in csv.DictReader(open(run / "csv" / "version_1" / "metrics.csv")) if r.get("train/loss")}
    assert max(first) <= 2 and min(second) >= 3 and max(second) == 4


def test_new_run_refuses_a_folder_with_checkpoints(smoke_run, shared_cache):
    tmp, run = smoke_run
    before = {p.name: p.stat().st_mtime_ns for p in (run / "checkpoints").iterdir()}
    env = dict(os.environ, MOREMOUSE_CACHE=str(shared_cache))
    r = subprocess.run([sys.executable, "-m", "moremouse.cli.train", "experiment=smoke", f"hydra.run.dir={run}"],
                       capture_output=True, text=True, env=env, cwd=tmp, timeout=900)
    assert r.returncode == 2 and "already holds the checkpoints" in r.stderr and "ckpt_path=" in r.stderr
    assert "Traceback" not in r.stderr
    assert {p.name: p.stat().st_mtime_ns for p in (run / "checkpoints").iterdir()} == before


def test_bad_override_is_one_clear_error(tmp_path):
    env = dict(os.environ, MOREMOUSE_CACHE=str(tmp_path / "cache"))
    r = subprocess.run([sys.executable, "-m", "moremouse.cli.train", "experiment=smoke", "ckpt_path=/nonexistent.ckpt",
                        f"hydra.run.dir={tmp_path / 'r'}"], capture_output=True, text=True, env=env)
    assert r.returncode == 2
    assert "ckpt_path not found" in r.stderr
    assert "Traceback" not in r.stderr


def test_eval_cli_on_checkpoint(smoke_run, shared_cache):
    tmp, run = smoke_run
    # the dataset this run trained on (other tests add datasets of other settings to the shared cache)
    roots = [Path(json.loads((run / "eval" / "summary.json").read_text())["notes"]["data"])]
    assert roots[0].parent == shared_cache / "data" and roots[0].is_dir()
    env = dict(os.environ, MOREMOUSE_CACHE=str(shared_cache))
    out = tmp / "eval_cli"
    r = subprocess.run([sys.executable, "-m", "moremouse.cli.evaluate", f"ckpt={run / 'checkpoints' / 'last.ckpt'}",
                        f"data_root={roots[0]}", f"out={out}", "eval.hull_resolution=24",
                        "data.generation.resolution=32", "real.enabled=false", "~methods.silhouette_fit",
                        f"hydra.run.dir={tmp / 'h'}"],
                       capture_output=True, text=True, env=env, timeout=900)
    assert r.returncode == 0, r.stderr[-3000:]
    rows = {row["method"]: row for row in csv.DictReader(open(out / "results.csv"))}
    assert set(rows) == {"moremouse", "moremouse_given_camera", "template", "mean_target", "retrieval", "retrieval_oracle"}
    assert json.loads((out / "summary.json").read_text())["psnr"] == pytest.approx(float(rows["moremouse"]["psnr"]))


def test_ddp_two_cpu_processes_train_both_stages(tmp_path, shared_cache):
    """`trainer=ddp` (the paper experiments' strategy) on 2 CPU processes: stage 1 leaves the
    deformation head unused, which plain DDP refused at step 2."""
    run = tmp_path / "ddp"
    _train(tmp_path, run, "trainer=ddp", "trainer.accelerator=cpu", "trainer.devices=2", "trainer.precision=32",
           "trainer.max_steps=3", "trainer.check_val_every_n_epoch=null", "stage2.trainer.max_steps=2",
           "final_eval=false", cache=shared_cache)
    assert torch.load(run / "checkpoints" / "last.ckpt", weights_only=True)["global_step"] == 3
    assert torch.load(run / "stage2" / "checkpoints" / "last.ckpt", weights_only=True)["global_step"] == 2
