"""moremouse-eval-real: a checkpoint on the six real views of markerless_mouse_1 frame 0.

Placement (fit mesh through the scene-frame cameras), canonical-frame estimate, input
preprocessing, score bookkeeping (an oracle that renders the fit), both model frames with a
random tiny network, and the CLI (end to end, missing checkpoint / assets)."""

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from omegaconf import OmegaConf

import moremouse.configs
from moremouse.baselines.base import ReconstructionMethod
from moremouse.capture.real import render_fit_masks
from moremouse.evaluation.real_frame import (LABEL_BOX, RealFrameConfig, evaluate_real_frame, label_in_crop,
                                             load_checkpoint_network, model_input, preprocess_settings, run_real_frame)
from moremouse.evaluation.real_scene import (REQUIRED, canonical_rotation, load_real_frame, refuse_inside_assets,
                                             resolve_assets)
from moremouse.metrics import mask_iou
from moremouse.models import MoReMouseNet

pytestmark = pytest.mark.usefixtures("one_thread")
TINY = Path(moremouse.configs.__file__).parent / "model" / "tiny.yaml"
SCALE = 0.06  # 38x34 renders: seconds per evaluation with the tiny network
SETTINGS = {"input_fraction": 0.75, "input_size": [64, 64], "background": [1.0, 1.0, 1.0]}


def tiny_net(frame="world"):
    torch.manual_seed(0)
    return MoReMouseNet.from_config(OmegaConf.load(TINY), frame=frame).eval()


#: the real markerless_mouse_1 frame-0 files the loader reads
needs_frame0 = pytest.mark.assets(*REQUIRED)


@pytest.fixture(scope="module")
def real_root(assets_root):
    return assets_root


@pytest.fixture(scope="module")
def frames(real_root):
    return {mode: load_real_frame(str(real_root), mode) for mode in (None, "heading", "body_axis")}


@pytest.fixture(scope="module")
def tiny_ckpt(tmp_path_factory):
    """A minimal training checkpoint (what load_network reads) in RUN/checkpoints/."""
    net = tiny_net()
    path = tmp_path_factory.mktemp("run") / "checkpoints" / "last.ckpt"
    path.parent.mkdir()
    torch.save({"hyper_parameters": {"model": OmegaConf.to_container(OmegaConf.load(TINY))},
                "state_dict": {f"net.{k}": v for k, v in net.state_dict().items()}}, path)
    return path


# -- placement ---------------------------------------------------------------------------------------
@needs_frame0
@pytest.mark.parametrize("mode", [None, "heading", "body_axis"])
def test_fit_mesh_through_scene_cameras_reproduces_the_projected_masks(frames, mode):
    fr = frames[mode]
    w, h = 160, 142
    projected = fr.fit_masks(w, h)  # the fit in DANNCE mm through the DANNCE calibration
    scene = render_fit_masks(fr.vertices, fr.faces, fr.cameras.resized(w, h))
    area = projected.mean((1, 2, 3))
    assert bool(((area > 0.01) & (area < 0.2)).all()), area
    iou = mask_iou(scene, projected)
    assert bool((iou > 0.95).all()), iou
    assert fr.masks.shape == (6, 569, 640, 1) and fr.images.shape == (6, 569, 640, 3)
    assert float(fr.vertices.norm(dim=1).max()) < 0.87  # inside the NeRF sampling sphere


@needs_frame0
def test_canonical_frame_of_the_rearing_fit(frames):
    for mode in ("heading", "body_axis"):
        fr = frames[mode]
        M = fr.rotation.double()
        assert torch.allclose(M @ M.T, torch.eye(3, dtype=M.dtype), atol=1e-5) and float(torch.det(M)) > 0.999
        info = fr.placement["canonical"]
        assert info["mode"] == mode and info["body_pitch_deg"] > 45  # a rearing mouse
    # heading keeps the world up; body_axis un-rears the body: its long axis becomes y
    assert torch.allclose(frames["heading"].rotation[2], torch.tensor([0.0, 0.0, 1.0]), atol=1e-6)
    v = frames["body_axis"].vertices
    cov = torch.cov((v - v.mean(0)).T)
    assert int(torch.linalg.eigh(cov)[1][:, -1].abs().argmax()) == 1
    assert frames[None].placement["canonical"]["mode"].startswith("none")


def _synthetic_mouse(heading_deg, pitch_deg, rng):
    """An elongated body along the head direction a (yaw, pitch), a head blob at its front, a tail on the floor behind."""
    th, p = math.radians(heading_deg), math.radians(pitch_deg)
    h = np.array([math.cos(th), math.sin(th), 0.0])
    a = math.cos(p) * h + math.sin(p) * np.array([0.0, 0.0, 1.0])
    body = rng.normal(size=(400, 1)) * 20 * a + rng.normal(size=(400, 3)) * 4
    head = 35 * a + rng.normal(size=(80, 3)) * 3
    tail = -np.linspace(10, 80, 60)[:, None] * h + rng.normal(size=(60, 3))
    v = np.concatenate([body, head, tail]) + np.array([100.0, 20.0, 40.0])
    is_tail = np.r_[np.zeros(480, bool), np.ones(60, bool)]
    is_head = np.r_[np.zeros(400, bool), np.ones(80, bool), np.zeros(60, bool)]
    return v, is_tail, is_head, a, h


@pytest.mark.parametrize("heading,pitch", [(-2.0, 70.0), (135.0, 20.0), (-100.0, 5.0)])
def test_canonical_rotation_recovers_heading_and_pitch(heading, pitch):
    v, tail, head, a, h = _synthetic_mouse(heading, pitch, np.random.default_rng(0))
    M, info = canonical_rotation(v, tail, head, "body_axis")
    assert info["heading_deg"] == pytest.approx(heading, abs=4) and info["body_pitch_deg"] == pytest.approx(pitch, abs=4)
    assert M @ a == pytest.approx([0, -1, 0], abs=0.05)  # head towards -y
    assert M[0] @ [0, 0, 1] == pytest.approx(0, abs=1e-6)  # the left axis stays horizontal
    Mh, _ = canonical_rotation(v, tail, head, "heading")
    assert Mh @ h == pytest.approx([0, -1, 0], abs=0.05) and Mh[2] == pytest.approx([0, 0, 1])
    assert np.cross(Mh[0], Mh[1]) == pytest.approx(Mh[2], abs=1e-6)  # right-handed: +x = the animal's left


# -- input -------------------------------------------------------------------------------------------
@needs_frame0
def test_model_input_is_the_masked_mouse_on_white(frames):
    fr = frames[None]
    for k in range(6):
        rgb, mask, cam, A = model_input(fr, k, SETTINGS, mask_input=True)
        assert rgb.shape == (64, 64, 3) and mask.shape == (64, 64, 1) and (cam.width, cam.height) == (64, 64)
        assert torch.allclose(cam.K[0], A @ fr.cameras.K[k]) and torch.equal(cam.R[0], fr.cameras.R[k])
        outside = mask[..., 0] < 1e-3
        assert float(rgb[outside].min()) > 0.999  # everything off the fit mask is background
        assert float(rgb[mask[..., 0] > 0.99].mean()) < 0.5  # the dark mouse
        assert not label_in_crop(A, (64, 64))
        raw, _, _, A_raw = model_input(fr, k, SETTINGS, mask_input=False)
        assert torch.equal(A_raw, A) and float(raw[outside].mean()) < 0.97  # the real arena shows through
        blank, b_mask, b_cam, A_b = model_input(fr, k, SETTINGS, mask_input=True, blank=True)
        assert bool((blank == 1).all()) and torch.equal(b_mask, mask) and torch.equal(b_cam.K, cam.K)


def test_label_in_crop_geometry():
    # a window of 64 px over source pixels [0, 128)^2 covers the label; one over [300, 428)^2 does not
    zoom = torch.tensor([[0.5, 0, 0], [0, 0.5, 0], [0, 0, 1.0]])
    assert label_in_crop(zoom, (64, 64))
    shifted = zoom.clone()
    shifted[:2, 2] = -150.0
    assert not label_in_crop(shifted, (64, 64)) and LABEL_BOX[2] < 300


def test_preprocess_settings_from_the_run_config(tmp_path):
    net = tiny_net()
    assert preprocess_settings(net, RealFrameConfig())["input_size"] == [64, 64]  # the encoder's size
    ckpt = tmp_path / "checkpoints" / "last.ckpt"
    ckpt.parent.mkdir()
    OmegaConf.save({"data": {"sample": {"input_fraction": 0.6, "input_size": None},
                             "generation": {"resolution": 96, "source": {"background": "black"}}}},
                   tmp_path / "config.yaml")
    s = preprocess_settings(net, RealFrameConfig(), str(ckpt))
    assert (s["input_fraction"], s["input_size"], s["background"]) == (0.6, [96, 96], [0.0, 0.0, 0.0])
    assert set(s["sources"].values()) == {"run config"}
    s = preprocess_settings(net, RealFrameConfig(input_fraction=0.8, input_size=[32, 48]), str(ckpt))
    assert (s["input_fraction"], s["input_size"], s["sources"]["input_size"]) == (0.8, [32, 48], "config")


# -- scores ------------------------------------------------------------------------------------------
class FitOracle(ReconstructionMethod):
    """'Reconstructs' the fit mesh itself in the scene frame; nothing from a blank (all-white) input."""

    def __init__(self, frame):
        self.frame, self.inputs = frame, []

    def predict(self, input_rgb, input_mask, cameras, input_camera=None):
        self.inputs.append(input_rgb)
        mask = render_fit_masks(self.frame.vertices, self.frame.faces, cameras)
        if bool((input_rgb == 1).all()):
            mask = torch.zeros_like(mask)
        return {"rgb": 1 - 0.8 * mask.expand(-1, -1, -1, 3), "mask": mask}


@needs_frame0
def test_scores_of_an_oracle(frames):
    res = evaluate_real_frame(FitOracle(frames["body_axis"]), frames["body_axis"], SETTINGS,
                              RealFrameConfig(render_scale=SCALE))
    assert len(res["views"]) == 6 and res["render_size"] == [34, 38]
    for k, v in enumerate(res["views"]):
        assert v["iou_input_cam"] > 0.99 and len(v["iou_other_cams"]["values"]) == 5
        assert v["camera"] not in v["iou_other_cams"]["cameras"] and v["iou_other_cams"]["mean"] > 0.99
        assert v["blank"]["iou_input_cam"] == 0 and v["blank"]["iou_other_cams"]["mean"] == 0
        assert v["iou_vs_blank"] == 0 and v["pred_mask_area"][k] == pytest.approx(res["fit_mask_area"][k], abs=2e-3)
        assert v["blank"]["pred_mask_area"] == [0.0] * 6
    assert np.allclose(res["cross_view_iou"], 1.0) and res["summary"]["cross_view_iou_mean"] == pytest.approx(1.0)


@pytest.mark.slow
@needs_frame0
@pytest.mark.parametrize("frame", ["world", "input_view"])
def test_tiny_network_in_both_frames(real_root, tmp_path, frame):
    res = run_real_frame(None, tmp_path / "out", RealFrameConfig(render_scale=SCALE), str(real_root), net=tiny_net(frame))
    saved = json.loads((tmp_path / "out" / "real_frame.json").read_text())
    assert saved["model_frame"] == frame and saved["summary"] == pytest.approx(res["summary"])
    canonical = saved["placement"]["canonical"]["mode"]
    assert canonical == "body_axis" if frame == "world" else canonical.startswith("none")
    for v in saved["views"]:
        for r in (v, v["blank"]):
            assert 0 <= r["iou_input_cam"] <= 1 and len(r["iou_other_cams"]["values"]) == 5
            assert r["iou_other_cams"]["mean"] == pytest.approx(np.mean(r["iou_other_cams"]["values"]))
            assert len(r["pred_mask_area"]) == 6 and all(0 <= a <= 1 for a in r["pred_mask_area"])
        assert 0 <= v["iou_vs_blank"] <= 1 and v["label_in_crop"] is False
    cross = np.array(saved["cross_view_iou"])
    assert cross.shape == (6, 6) and np.allclose(np.diag(cross), 1) and ((cross >= 0) & (cross <= 1)).all()
    md = (tmp_path / "out" / "real_frame.md").read_text()
    assert md.count("(Camera") == 6 and "| mean |" in md
    # world-frame models are also placed by the pose estimate (issue #20 §6), beside the fit-placement oracle
    est = saved.get("estimated_placement")
    if frame == "world":
        assert len(est["views"]) == 6 and "Placed by the pose estimate" in md
        for k, v in enumerate(est["views"]):
            assert 0 <= v["viewpoint_error_deg"] <= 180 and len(v["keypoint_error_mm"]["per_keypoint"]) == 22
            assert np.isfinite(v["keypoint_error_mm"]["median"]) and v["reprojection_error_px"]["median"] >= 0
            assert 0 <= v["iou_other_cams"] <= 1
            assert v["oracle_iou_other_cams"] == pytest.approx(saved["views"][k]["iou_other_cams"]["mean"])
    else:
        assert est is None
    from PIL import Image

    w, h = Image.open(tmp_path / "out" / "real_frame.png").size
    assert w > 8 * 38 and h > 7 * 34  # 8 columns x (1 + 6) rows of 38x34 tiles


def test_missing_assets_and_checkpoint_errors(tmp_path, monkeypatch):
    with pytest.raises(FileNotFoundError, match="real frame-0 assets missing under .*MOREMOUSE_ASSETS"):
        resolve_assets(str(tmp_path))
    monkeypatch.setenv("MOREMOUSE_ASSETS", str(tmp_path / "nowhere"))
    with pytest.raises(FileNotFoundError, match=r"looked in \$MOREMOUSE_ASSETS .*\.\./shared/assets"):
        resolve_assets()
    with pytest.raises(FileNotFoundError, match="checkpoint not found"):
        load_checkpoint_network(str(tmp_path / "none.ckpt"))
    bad = tmp_path / "bad.ckpt"
    bad.write_bytes(b"not a checkpoint\n" * 10)
    with pytest.raises(ValueError, match="bad.ckpt: not a readable checkpoint, truncated or corrupt") as exc:
        load_checkpoint_network(str(bad))
    assert "\n" not in str(exc.value)


@needs_frame0
def test_refuses_to_write_into_the_assets(real_root):
    with pytest.raises(ValueError, match="inside the asset folder"):
        refuse_inside_assets(real_root / "real" / "eval_here", str(real_root))


# -- CLI ---------------------------------------------------------------------------------------------
def _cli(tmp_path, *args, env=None):
    env = dict(os.environ if env is None else env, OMP_NUM_THREADS="1")
    return subprocess.run([sys.executable, "-m", "moremouse.cli.eval_real", f"hydra.run.dir={tmp_path / 'h'}", *args],
                          capture_output=True, text=True, env=env, timeout=600)


@pytest.mark.slow
@needs_frame0
def test_cli_end_to_end(real_root, tiny_ckpt, tmp_path):
    r = _cli(tmp_path, f"ckpt_path={tiny_ckpt}", f"out={tmp_path / 'ev'}", f"real.render_scale={SCALE}")
    assert r.returncode == 0, r.stderr[-3000:]
    for name in ("real_frame.json", "real_frame.md", "real_frame.png"):
        assert (tmp_path / "ev" / name).is_file()
    saved = json.loads((tmp_path / "ev" / "real_frame.json").read_text())
    assert saved["checkpoint"] == str(tiny_ckpt) and len(saved["views"]) == 6
    assert saved["preprocess"]["sources"]["input_size"] == "default"  # no run config beside this checkpoint
    md = (tmp_path / "ev" / "real_frame.md").read_text()
    assert md.strip() in r.stdout  # the printed report is the written one
    # the mean row carries the summary's numbers (a bare '| mean |' would pass with empty cells)
    mean_row = [ln for ln in md.splitlines() if ln.startswith("| mean |")]
    assert len(mean_row) == 1
    cells = [c.strip() for c in mean_row[0].strip("|").split("|")][1:6]
    s = saved["summary"]
    expected = [s[k] for k in ("iou_input_cam", "iou_other_cams", "blank_iou_input_cam", "blank_iou_other_cams",
                               "iou_vs_blank")]
    assert [float(c) for c in cells] == pytest.approx(expected, abs=5e-5) and all(0 <= x <= 1 for x in expected)
    for v in saved["views"]:  # one row per input view, with its IoU
        row = [ln for ln in md.splitlines() if ln.startswith(f"| {v['input_view']} ({v['camera']}) |")]
        assert len(row) == 1 and float(row[0].split("|")[2]) == pytest.approx(v["iou_input_cam"], abs=5e-5)


@pytest.mark.slow
def test_cli_missing_checkpoint(tmp_path):
    r = _cli(tmp_path, f"ckpt_path={tmp_path / 'missing.ckpt'}", f"out={tmp_path / 'ev'}")
    assert r.returncode == 2 and r.stderr.strip().splitlines() == [f"error: checkpoint not found: {tmp_path / 'missing.ckpt'}"]
    assert not (tmp_path / "ev").exists()


def test_missing_assets_with_a_valid_checkpoint(tmp_path, tiny_ckpt):
    """What the CLI prints as its one error line (``assets_dir`` defaults to $MOREMOUSE_ASSETS)."""
    with pytest.raises(FileNotFoundError) as exc:
        run_real_frame(str(tiny_ckpt), tmp_path / "ev", RealFrameConfig(), str(tmp_path / "no_assets"))
    msg = str(exc.value)
    assert msg.startswith("real assets not found") and "MOREMOUSE_ASSETS" in msg and "no_assets" in msg and "\n" not in msg
    assert not (tmp_path / "ev").exists()
