"""Scoring renders made elsewhere: moremouse-export-eval -> renders by a script -> moremouse-eval
with ``external_renders`` gives the scores of the same method scored directly (to PNG 8-bit
quantisation); mismatched or incomplete folders are refused with one line."""

from __future__ import annotations

import csv
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from moremouse.baselines import ExternalRenders, MoReMouseMethod, build_methods, scene_context
from moremouse.baselines.contract_check import ContractCall, check_method
from moremouse.cameras import Cameras
from moremouse.errors import ConfigError, InputError, InputNotFoundError
from moremouse.evaluation import EvalConfig, evaluate_methods
from moremouse.evaluation.export import dataset_id, render_files
from moremouse.evaluation.runner import eval_dataset, target_cameras
from moremouse.utils.images import read_image, save_png

pytestmark = pytest.mark.usefixtures("one_thread")
#: the evaluation settings of every run here (CLI overrides and the in-process EvalConfig agree)
EVAL = {"hull_resolution": 16, "input_size": None, "input_fraction": 0.75, "seed": 0, "embedding_scores": False}
EVAL_ARGS = [f"eval.{k}={'null' if v is None else str(v).lower()}" for k, v in EVAL.items()]


def _tiny_method():
    from test_method_contract import _tiny_net

    return MoReMouseMethod(net=_tiny_net(), label="tiny")


def _cli(module, *args, tmp):
    return subprocess.run([sys.executable, "-m", f"moremouse.cli.{module}", *args, f"hydra.run.dir={tmp / 'h'}"],
                          capture_output=True, text=True, env=dict(os.environ, OMP_NUM_THREADS="1"), timeout=600)


def _cameras(rec, key="targets"):
    recs = rec[key] if key == "targets" else [rec[key]]
    return Cameras(torch.tensor([r["K"] for r in recs]), torch.tensor([r["R"] for r in recs]),
                   torch.tensor([r["t"] for r in recs]), recs[0]["width"], recs[0]["height"])


def render_export(export: Path, out: Path, method) -> Path:
    """What a user's script does: read each exported scene, run the method, write view_VV(.png, _mask.png)."""
    manifest = json.loads((export / "manifest.json").read_text())
    for s in manifest["scenes"]:
        cams = json.loads((export / s["dir"] / "cameras.json").read_text())
        with np.load(export / s["dir"] / "input.npz", allow_pickle=False) as z:
            rgb, mask = torch.from_numpy(z["rgb"]), torch.from_numpy(z["mask"])
        pred = method.predict(rgb, mask, _cameras(cams), input_camera=_cameras(cams, "input"))
        for j, rec in enumerate(cams["targets"]):
            names = render_files(rec["view"])
            save_png(out / s["dir"] / names["rgb"], pred["rgb"][j])
            save_png(out / s["dir"] / names["mask"], pred["mask"][j], keep_gray=True)
    shutil.copy(export / "manifest.json", out / "manifest.json")
    return out


@pytest.fixture(scope="module")
def export_dir(ball_root, tmp_path_factory):
    tmp = tmp_path_factory.mktemp("export")
    r = _cli("export_eval", f"data_root={ball_root}", f"out={tmp / 'exp'}", *EVAL_ARGS, tmp=tmp)
    assert r.returncode == 0, r.stderr[-3000:]
    assert "exported 2 scenes (6 target views at 32x32" in r.stdout
    return tmp / "exp"


def _methods():
    """The methods rendered into the export: the tiny network (random init: its masks stay below
    0.5, IoU 0) and the example plug-in's ellipsoid (a real silhouette, IoU > 0)."""
    from test_method_contract import _example_plugin

    return {"tiny": _tiny_method(), "ellipsoid": _example_plugin()}


@pytest.fixture(scope="module")
def renders_dirs(export_dir, tmp_path_factory):
    base = tmp_path_factory.mktemp("renders")
    return {name: render_export(export_dir, base / name, m) for name, m in _methods().items()}


@pytest.fixture(scope="module")
def renders_dir(renders_dirs):
    return renders_dirs["tiny"]


def test_export_holds_the_inputs_and_cameras_evaluate_methods_uses(ball_root, export_dir):
    cfg = EvalConfig(**EVAL)
    ds, n = eval_dataset(str(ball_root), cfg)
    manifest = json.loads((export_dir / "manifest.json").read_text())
    assert manifest["layout"] == "moremouse-eval-export" and manifest["layout_version"] == 1
    data = json.loads((ball_root / "manifest.json").read_text())
    assert manifest["num_scenes"] == n == 2
    assert manifest["dataset_id"] == dataset_id(data["generation"], data["body"], data["pose_prior"])
    for i, s in enumerate(manifest["scenes"]):
        sample = ds[i]
        folder = export_dir / s["dir"]
        with np.load(folder / "input.npz", allow_pickle=False) as z:
            assert torch.equal(torch.from_numpy(z["rgb"]), sample["input_rgb"])
            assert torch.equal(torch.from_numpy(z["mask"]), sample["input_mask"])
        png = torch.from_numpy(read_image(folder / "input.png"))
        assert (png - sample["input_rgb"]).abs().max() <= 0.5 / 255 + 1e-6
        assert read_image(folder / "input_rgba.png", channels=None).shape[-1] == 4
        cams = json.loads((folder / "cameras.json").read_text())
        assert s["input_view"] == cams["input"]["view"] == int(sample["input_view"])
        assert s["target_views"] == [r["view"] for r in cams["targets"]] == sample["target_views"].tolist()
        want = target_cameras(sample, cfg)
        got = _cameras(cams)
        assert torch.allclose(got.K, want.K) and torch.allclose(got.R, want.R) and torch.allclose(got.t, want.t)
        assert torch.allclose(_cameras(cams, "input").K[0], sample["input_K_pre"])
        w2c_in = torch.tensor(cams["input"]["w2c"], dtype=torch.float64)
        for rec in cams["targets"]:
            c2w = torch.tensor(rec["c2w"], dtype=torch.float64)
            assert torch.allclose(c2w @ torch.tensor(rec["w2c"], dtype=torch.float64), torch.eye(4, dtype=torch.float64),
                                  atol=1e-6)
            # the target's centre seen from the input camera
            assert torch.allclose(torch.tensor(rec["pose_in_input_frame"], dtype=torch.float64)[:3, 3],
                                  (w2c_in @ c2w)[:3, 3], atol=1e-9)
            assert rec["distance_to_origin"] == pytest.approx(2.22, rel=1e-5)


@pytest.mark.slow  # runs moremouse-eval end to end (a CLI process)
def test_round_trip_scores_equal_direct_scoring(ball_root, renders_dirs, tmp_path):
    direct = evaluate_methods(_methods(), str(ball_root), EvalConfig(**EVAL), progress=False)
    specs = [f"+methods.ext_{n}={{name: external_renders, root: {p}}}" for n, p in renders_dirs.items()]
    r = _cli("evaluate", f"data_root={ball_root}", "~methods", *specs, f"out={tmp_path / 'ev'}", *EVAL_ARGS, tmp=tmp_path)
    assert r.returncode == 0, r.stderr[-3000:]
    scored = json.loads((tmp_path / "ev" / "all_methods.json").read_text())
    rows = list(csv.DictReader(open(tmp_path / "ev" / "per_view.csv")))
    # no ext_*@blank / ext_*@shuffled rows: controls not available
    assert {row["method"] for row in rows} == {f"ext_{n}" for n in direct}
    summary = (tmp_path / "ev" / "summary.md").read_text()
    assert direct["ellipsoid"]["iou"] > 0.05  # a silhouette that overlaps the hull, so IoU is compared for real
    for name, want in direct.items():
        ext = scored[f"ext_{name}"]
        assert ext["count"] == want["count"] == 6
        assert ext["psnr"] == pytest.approx(want["psnr"], abs=0.02)  # 8-bit PNG of the renders
        assert ext["ssim"] == pytest.approx(want["ssim"], abs=2e-3)
        assert ext["iou"] == pytest.approx(want["iou"], abs=1e-2)
        mine = [row for row in rows if row["method"] == f"ext_{name}"]
        assert np.allclose([float(row["psnr"]) for row in mine], want["per_view"]["psnr"], atol=0.05)
        assert np.allclose([float(row["iou"]) for row in mine], want["per_view"]["iou"], atol=0.02)
        assert [(int(row["scene"]), int(row["view"])) for row in mine] == [tuple(v) for v in want["per_view"]["views"]]
        assert f"ext_{name}: controls not available" in summary
        assert ext["input_controls_status"].startswith("controls not available")


def _manifest_cameras(s, size=32):
    """A manifest scene record's target cameras (its exported size, then resized to ``size``)."""
    recs = s["target_cameras"]
    cams = Cameras(torch.tensor([c["K"] for c in recs]), torch.tensor([c["R"] for c in recs]),
                   torch.tensor([c["t"] for c in recs]), *s["target_size"][::-1])
    return cams.resized(size, size)


def _copy(src: Path, dst: Path) -> Path:
    shutil.copytree(src, dst)
    return dst


def test_incomplete_folder_names_the_missing_render(renders_dir, tmp_path):
    bad = _copy(renders_dir, tmp_path / "r")
    (bad / "scene_0001" / render_files(json.loads((bad / "manifest.json").read_text())["scenes"][1]["target_views"][0])
     ["rgb"]).unlink()
    with pytest.raises(InputNotFoundError, match=r"1 render\(s\) missing, e.g. scene_0001/view_\d\d.png"):
        ExternalRenders(str(bad))


def test_folder_for_another_dataset_or_layout_is_refused(renders_dir, tmp_path):
    from test_data_fakes import tiny_generation

    ctx = scene_context({"name": "procedural"}, {"name": "synthetic", "seed": 0}, tiny_generation(resolution=16))
    with pytest.raises(ConfigError, match="renders exported for dataset '.*', this evaluation's dataset is"):
        build_methods({"ext": {"name": "external_renders", "root": str(renders_dir)}}, ctx)
    bad = _copy(renders_dir, tmp_path / "r")
    doc = json.loads((bad / "manifest.json").read_text())
    (bad / "manifest.json").write_text(json.dumps({**doc, "layout_version": 99}))
    with pytest.raises(InputError, match="export layout version 99"):
        ExternalRenders(str(bad))
    (bad / "manifest.json").unlink()
    with pytest.raises(InputNotFoundError, match="no manifest.json; copy the moremouse-export-eval"):
        ExternalRenders(str(bad))


def test_other_eval_settings_or_scenes_are_refused(ball_root, renders_dir):
    ext = {"ext": ExternalRenders(str(renders_dir))}
    with pytest.raises(ConfigError, match="were not exported|differ from the exported ones"):
        evaluate_methods(ext, str(ball_root), EvalConfig(**{**EVAL, "seed": 3}), progress=False)
    with pytest.raises(ConfigError, match="exported for 32x32 targets, the evaluation asks 16x16") as err:
        evaluate_methods(ext, str(ball_root), EvalConfig(**{**EVAL, "resolution": 16}), progress=False)
    assert "\n" not in str(err.value)  # the CLIs print it as one `error:` line
    with pytest.raises(ConfigError, match="differ from the exported ones"):
        evaluate_methods(ext, str(ball_root), EvalConfig(**{**EVAL, "input_fraction": 0.5}), progress=False)
    with pytest.raises(ConfigError, match="scene 7 was not exported"):
        ext["ext"].predict(torch.ones(32, 32, 3), torch.ones(32, 32, 1), Cameras(
            torch.eye(3)[None], torch.eye(3)[None], torch.zeros(1, 3), 32, 32), scene=7, target_views=[1])


def test_wrong_size_needs_resize_and_masks_come_from_alpha_or_background(renders_dir, tmp_path):
    bad = _copy(renders_dir, tmp_path / "r")
    s = json.loads((bad / "manifest.json").read_text())["scenes"][0]
    names = [render_files(v) for v in s["target_views"]]
    big = read_image(bad / s["dir"] / names[0]["rgb"])
    from PIL import Image

    Image.fromarray((big * 255 + 0.5).astype(np.uint8)).resize((64, 64)).save(bad / s["dir"] / names[0]["rgb"])
    (bad / s["dir"] / names[0]["mask"]).unlink()
    rgba = np.concatenate([big, np.full((32, 32, 1), 0.0, np.float32)], -1)
    rgba[8:24, 8:24, 3] = 1.0
    Image.fromarray((rgba * 255 + 0.5).astype(np.uint8), "RGBA").save(bad / s["dir"] / names[1]["rgb"])
    (bad / s["dir"] / names[1]["mask"]).unlink()
    grey = np.ones((32, 32, 3), np.float32)
    grey[4:10, 4:20] = 0.5
    save_png(bad / s["dir"] / names[2]["rgb"], grey)
    (bad / s["dir"] / names[2]["mask"]).unlink()
    args = (torch.ones(32, 32, 3), torch.ones(32, 32, 1), _manifest_cameras(s))
    with pytest.raises(InputError, match=r"view_\d\d.png: 64x64 pixels, its camera is 32x32; render at the exported"):
        ExternalRenders(str(bad)).predict(*args, scene=s["scene"], target_views=s["target_views"])
    out = ExternalRenders(str(bad), resize=True).predict(*args, scene=s["scene"], target_views=s["target_views"])
    assert out["rgb"].shape == (3, 32, 32, 3) and out["mask"].shape == (3, 32, 32, 1)
    alpha = torch.zeros(32, 32)
    alpha[8:24, 8:24] = 1
    assert torch.equal(out["mask"][1, ..., 0], alpha)  # mask = alpha, rgb composited over white
    assert torch.allclose(out["rgb"][1][alpha == 0], torch.ones(1, 3))
    expected = torch.zeros(32, 32)
    expected[4:10, 4:20] = 1
    assert torch.equal(out["mask"][2, ..., 0], expected)  # mask = differs from the white background


def test_external_method_meets_the_contract_on_its_export(renders_dir):
    """The contract check with the export's own cameras (two sizes via resize: true)."""
    manifest = json.loads((renders_dir / "manifest.json").read_text())
    calls = []
    for s, size in zip(manifest["scenes"], (32, 16)):
        views = s["target_views"][: 3 - (size == 16)]
        inp = s["input_camera"]
        calls.append(ContractCall(torch.ones(32, 32, 3), torch.ones(32, 32, 1),
                                  _manifest_cameras(s, size)[list(range(len(views)))],
                                  Cameras(torch.tensor([inp["K"]]), torch.tensor([inp["R"]]), torch.tensor([inp["t"]]),
                                          inp["width"], inp["height"]), {"scene": s["scene"], "target_views": views}))
    report = check_method(ExternalRenders(str(renders_dir), resize=True), calls)
    assert report.ok, report.summary()
    assert report.notes["input_camera=None"] == "works"


def test_export_at_another_resolution_and_fewer_scenes(ball_root, tmp_path):
    from moremouse.evaluation.export import export_eval

    doc = export_eval(str(ball_root), tmp_path / "x", EvalConfig(**{**EVAL, "resolution": 16, "max_scenes": 1}),
                      progress=False)
    assert doc["num_scenes"] == 1 and len(doc["scenes"]) == 1 and doc["target_size"] == [16, 16]
    assert doc["eval"]["resolution"] == 16 and doc["eval"]["max_scenes"] == 1
    cams = json.loads((tmp_path / "x" / doc["scenes"][0]["dir"] / "cameras.json").read_text())
    assert all(r["width"] == r["height"] == 16 for r in cams["targets"])
    assert cams["input"]["width"] == 32  # the input keeps the preprocessed input size
    ds, _ = eval_dataset(str(ball_root), EvalConfig(**EVAL))
    K = ds[0]["target_K"]
    assert torch.allclose(_cameras(cams).K[:, :2], K[:, :2] * 0.5)  # intrinsics of the 16x16 views


def test_embedding_renders_all_or_none(renders_dir, tmp_path):
    bad = _copy(renders_dir, tmp_path / "r")
    scenes = json.loads((bad / "manifest.json").read_text())["scenes"]
    files = [(bad / s["dir"], render_files(v)) for s in scenes for v in s["target_views"]]
    for folder, names in files:
        shutil.copy(folder / names["rgb"], folder / names["embedding"])
    s = scenes[0]
    out = ExternalRenders(str(bad)).predict(torch.ones(32, 32, 3), torch.ones(32, 32, 1), _manifest_cameras(s),
                                            scene=s["scene"], target_views=s["target_views"])
    assert torch.equal(out["embedding"], out["rgb"])  # the copied PNGs (no alpha): read back unchanged
    (files[-1][0] / files[-1][1]["embedding"]).unlink()
    with pytest.raises(InputNotFoundError, match="embedding renders for some views only; 1 missing"):
        ExternalRenders(str(bad))
