"""The released tiny weights (moremouse.weights): the file loads, its hash matches its card, and
it reproduces the card's check figures on the first held-out scenes of the embedded default."""

from __future__ import annotations

import json
import shutil

import pytest

from moremouse.utils.checkpoint import CheckpointError
from moremouse.weights import DEFAULT, RELEASE_DIR, card, released_checkpoint, sha256

#: the check figures are recomputed on this machine's CPU with the same code and data: they agree
#: to float rounding; this bound covers BLAS differences between machines
PSNR_TOL_DB, IOU_TOL = 0.05, 0.005


def test_release_card_and_hash():
    info = card()
    path = released_checkpoint()  # verifies the sha256
    assert path.stat().st_size <= 10 * 1024 * 1024 and info["bytes"] == path.stat().st_size
    assert sha256(path) == info["sha256"]
    for key in ("command", "commit", "config", "check"):
        assert info[key], key


def test_release_loads_weights_only():
    from moremouse.baselines.moremouse_method import load_network
    from moremouse.utils.checkpoint import load_torch_file

    raw = load_torch_file(released_checkpoint(), "checkpoint")  # torch.load(weights_only=True)
    assert set(raw) == {"hyper_parameters", "state_dict"}
    net = load_network(str(released_checkpoint()))
    assert net.num_parameters()["total"] > 0


def test_a_damaged_release_is_refused(tmp_path, monkeypatch):
    import moremouse.weights as weights

    for name in (f"{DEFAULT}.json", card()["file"]):
        shutil.copy(RELEASE_DIR / name, tmp_path / name)
    with open(tmp_path / card()["file"], "r+b") as f:
        f.seek(100)
        f.write(b"\x00" * 16)
    monkeypatch.setattr(weights, "RELEASE_DIR", tmp_path)
    with pytest.raises(CheckpointError, match="sha256"):
        weights.released_checkpoint()
    with pytest.raises(CheckpointError, match="no released weights"):
        weights.card("nope")


@pytest.mark.slow
def test_release_reproduces_its_check_figures(default_data_root):
    from moremouse.evaluation.release import release_check_figures

    info = card()
    got = release_check_figures(str(released_checkpoint()), str(default_data_root))
    assert got["settings"] == info["check"]["settings"]
    assert abs(got["psnr"] - info["check"]["psnr"]) < PSNR_TOL_DB, json.dumps(got)
    assert abs(got["iou"] - info["check"]["iou"]) < IOU_TOL, json.dumps(got)


@pytest.mark.slow
def test_reconstruct_uses_the_released_weights_by_default(default_data_root, tmp_path, shared_cache):
    """moremouse-reconstruct input=photo.png, no ckpt_path and no training: a mesh from the
    released weights (a held-out synthetic render as the photo)."""
    import os
    import subprocess
    import sys

    import numpy as np
    import trimesh
    from PIL import Image

    from moremouse.data.dataset import DenseViewDataset

    ds = DenseViewDataset(str(default_data_root), "eval")
    rgb = ds.reader.views(ds.indices[0], [0], ["rgb"])["rgb"][0]
    photo = tmp_path / "photo.png"
    Image.fromarray((np.clip(rgb, 0, 1) * 255).astype(np.uint8)).save(photo)
    out = tmp_path / "out"
    env = dict(os.environ, MOREMOUSE_CACHE=str(shared_cache), OMP_NUM_THREADS="1")
    r = subprocess.run([sys.executable, "-c", "from moremouse.cli.reconstruct import main; main()", f"input={photo}",
                        f"out={out}", "progress=false", f"hydra.run.dir={tmp_path / 'run'}"],
                       capture_output=True, text=True, env=env, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "released weights" in r.stdout + r.stderr
    meshes = list(out.rglob("mesh.obj"))
    assert meshes, sorted(p.name for p in out.rglob("*"))
    mesh = trimesh.load(meshes[0], force="mesh")
    assert len(mesh.faces) > 100


@pytest.mark.slow
def test_released_embedding_is_not_flat(default_data_root):
    """The released network's embedding beats the best flat colour (the mean foreground colour of
    the truth) inside the true mask on held-out views: a flat embedding (issue #19) fails this."""
    import torch

    from moremouse.baselines.moremouse_method import MoReMouseMethod
    from moremouse.data.dataset import DenseViewDataset, cameras_from_sample
    from moremouse.metrics.embedding import masked_psnr

    method = MoReMouseMethod(ckpt_path=str(released_checkpoint()))
    ds = DenseViewDataset(str(default_data_root), "eval", num_target_views=None, input_size=[64, 64],
                          deterministic=True)
    gains = []
    for i in range(2):
        sample = ds[i]
        pred = method.predict(sample["input_rgb"], sample["input_mask"], cameras_from_sample(sample, "target"),
                              input_camera=cameras_from_sample(sample, "input", preprocessed=True))
        emb, mask = sample["target_embedding"], sample["target_mask"]
        flat = ((emb * mask).sum((0, 1, 2)) / mask.sum()).expand_as(emb)
        gains.append(float((masked_psnr(pred["embedding"], emb, mask) - masked_psnr(flat, emb, mask)).mean()))
    assert min(gains) > 1.0, gains


# -- the released pose estimator (moremouse.pose) ---------------------------------------------------------
def test_pose_release_card_hash_and_check_figures():
    """The shipped estimator loads weights-only into float32, matches its card's sha256, and its check
    figures (4 evaluation views of the first 12 held-out frames) reproduce; the viewpoint target of
    issue #20 (median error <= 15 deg) holds on them."""
    from moremouse.evaluation.release import pose_check_figures
    from moremouse.pose.checkpoint import load_pose_estimator
    from moremouse.weights import POSE_DEFAULT

    info = card(POSE_DEFAULT)
    path = released_checkpoint(POSE_DEFAULT)
    assert path.stat().st_size <= 10 * 1024 * 1024 and sha256(path) == info["sha256"]
    for key in ("command", "commit", "config", "check", "heldout"):
        assert info[key], key
    est = load_pose_estimator(path)
    assert all(p.dtype.is_floating_point and p.dtype == __import__("torch").float32 for p in est.net.parameters())
    got = pose_check_figures(str(path))
    assert got["median_angle_deg"] == pytest.approx(info["check"]["median_angle_deg"], abs=0.2)
    assert got["mpjpe_raw_mm"] == pytest.approx(info["check"]["mpjpe_raw_mm"], abs=0.1)
    assert got["mpjpe_pa_mm"] == pytest.approx(info["check"]["mpjpe_pa_mm"], abs=0.1)
    assert got["median_angle_deg"] <= 15.0


def test_a_damaged_pose_release_is_refused(tmp_path, monkeypatch):
    import moremouse.weights as weights
    from moremouse.weights import POSE_DEFAULT

    for suffix in (".pt", ".json"):
        shutil.copy(RELEASE_DIR / f"{POSE_DEFAULT}{suffix}", tmp_path / f"{POSE_DEFAULT}{suffix}")
    blob = bytearray((tmp_path / f"{POSE_DEFAULT}.pt").read_bytes())
    blob[len(blob) // 2] ^= 0xFF
    (tmp_path / f"{POSE_DEFAULT}.pt").write_bytes(bytes(blob))
    monkeypatch.setattr(weights, "RELEASE_DIR", tmp_path)
    with pytest.raises(CheckpointError, match="sha256"):
        weights.released_checkpoint(POSE_DEFAULT)
