"""moremouse-capture end to end with the real body model, pose prior and mesh renderer."""

import json
import os
import subprocess
import sys

import pytest
import torch
from hydra import compose, initialize_config_module
from omegaconf import OmegaConf

from moremouse.capture import CaptureSequence
from moremouse.capture.pipeline import run_capture

TINY = ["num_frames=3", "image_size=48", "frames_per_call=3", "progress=false", "+body.target_vertices=600",
        "preview.num_frames=2", "preview.tile_width=32"]


def _cfg(overrides):
    with initialize_config_module("moremouse.configs", version_base="1.3"):
        cfg = compose("capture", overrides=overrides)
    c = OmegaConf.to_container(cfg, resolve=False)
    c["paths"] = {"output_dir": "unused"}  # the Hydra run dir only exists under hydra.main
    return OmegaConf.to_container(OmegaConf.create(c), resolve=True)


class Stop(Exception):
    pass


def test_presets_compose():
    paper = _cfg(["capture=paper"])
    assert (paper["num_frames"], paper["image_size"], paper["fps"]) == (18000, None, 100)
    assert _cfg([])["num_frames"] == 300 and _cfg(["capture=tiny"])["num_frames"] == 4


@pytest.mark.slow
def test_resume_after_interruption(tmp_path):
    cfg = _cfg(TINY)
    out = tmp_path / "cap"

    def stop_after_first(f):
        if f == 0:
            raise Stop()

    with pytest.raises(Stop):
        run_capture(cfg, out, on_frame=stop_after_first)
    seq = CaptureSequence(out)
    assert seq.frame_ids == [0]  # only the finished frame counts
    first = [p.stat().st_mtime_ns for p in sorted((out / "images").rglob("000000.png"))]
    os.unlink(out / "masks" / "Camera2" / "000000.png")  # frame 0 loses a file -> re-rendered
    stats = run_capture(cfg, out)
    assert stats["rendered"] == 3 and stats["skipped"] == 0
    kept = [p.stat().st_mtime_ns for p in sorted((out / "images").rglob("000001.png"))]
    stats = run_capture(cfg, out)
    assert stats["rendered"] == 0 and stats["skipped"] == 3
    assert kept == [p.stat().st_mtime_ns for p in sorted((out / "images").rglob("000001.png"))]
    assert first != [p.stat().st_mtime_ns for p in sorted((out / "images").rglob("000000.png"))]
    assert not [n for _, _, ns in os.walk(out) for n in ns if n.startswith(".") and n != ".lock"]  # no temp files
    # a resumed frame equals a freshly rendered one (the pose sequence is deterministic)
    fresh = tmp_path / "fresh"
    run_capture(cfg, fresh)
    a, b = CaptureSequence(out).frame(0), CaptureSequence(fresh).frame(0)
    assert torch.equal(a["images"], b["images"]) and torch.equal(a["params"].theta, b["params"].theta)
    with pytest.raises(ValueError, match="other settings"):
        run_capture({**cfg, "seed": 5}, out)


def test_cli_writes_layout_and_preview(tmp_path):
    out = tmp_path / "cap"
    cmd = [sys.executable, "-c", "from moremouse.cli.capture import main; main()", f"out={out}",
           f"hydra.run.dir={tmp_path / 'run'}", *TINY]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    stats = json.loads(r.stdout.strip().splitlines()[-1])
    assert stats["rendered"] == 3 and stats["cameras"] == 6
    seq = CaptureSequence(out)
    assert len(seq) == 3 and seq.meta["source"] == "synthetic" and seq.meta["complete_frames"] == [[0, 2]]
    assert (seq.cameras.width, seq.cameras.height) == (48, 43)  # 1152x1024 rig scaled, aspect kept
    fr = seq.frame(2)
    assert fr["images"].shape == (6, 43, 48, 3) and fr["params"].theta.shape[0] == 1
    m = fr["masks"][..., 0] > 0.5
    assert m.flatten(1).any(1).all(), "the mouse should be visible in every camera"
    bg = torch.tensor(seq.meta["background"])
    assert torch.allclose(fr["images"][~m].median(0).values, bg, atol=2 / 255)
    assert (out / "preview.png").is_file() and (out / "cameras.json").is_file()


def test_bad_input_messages(tmp_path):
    cfg = _cfg(TINY)
    with pytest.raises(ValueError, match="num_frames must be > 0"):
        run_capture({**cfg, "num_frames": 0}, tmp_path / "a")
    with pytest.raises(ValueError, match="unknown calibration format"):
        run_capture({**cfg, "calibration": str(tmp_path / "calib.xyz")}, tmp_path / "b")
    with pytest.raises(FileNotFoundError, match="calibration file not found"):
        run_capture({**cfg, "calibration": str(tmp_path / "label3d_dannce.mat")}, tmp_path / "c")
    (tmp_path / "file").write_text("x")
    with pytest.raises(ValueError, match="not writable"):
        run_capture(cfg, tmp_path / "file" / "cap")


def test_cli_bad_input_exits_2(tmp_path):
    cmd = [sys.executable, "-c", "from moremouse.cli.capture import main; main()", f"out={tmp_path / 'cap'}",
           f"hydra.run.dir={tmp_path / 'run'}", "progress=false", "calibration=/nonexistent/calib.xyz"]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "unknown calibration format" in r.stderr, r.stderr[-2000:]


def test_a_calibration_with_nan_or_singular_k_is_refused_before_any_frame(tmp_path):
    """Issue #22 item 1: a NaN K used to give a capture of NaN cameras with exit status 0."""
    from moremouse.cameras import Cameras, dannce_like_rig

    cams = dannce_like_rig(num_cameras=2)
    for what, message in (("nan", "K is not finite"), ("singular", "K is singular")):
        K = cams.K.clone()
        if what == "nan":
            K[0, 1, 1] = float("nan")
        else:
            K[0, 2, 2] = 0.0
        calib = tmp_path / f"{what}.json"
        Cameras(K, cams.R, cams.t, cams.width, cams.height, None, list(cams.names)).save(str(calib))
        out = tmp_path / f"cap_{what}"
        with pytest.raises(ValueError, match=message):
            run_capture({**_cfg(TINY), "calibration": str(calib)}, out)
        assert not (out / "capture.json").exists() and not (out / "images").exists()


def test_a_second_capture_into_a_held_folder_is_refused(tmp_path):
    """One capture at a time per folder: the second would sweep the first's temp files."""
    from moremouse.errors import RunDirError
    from moremouse.utils.output_folders import FolderLock

    out = tmp_path / "cap"
    out.mkdir()
    holder = FolderLock(out, "moremouse-capture").acquire()
    try:
        with pytest.raises(RunDirError, match="in use by another moremouse-capture"):
            run_capture(_cfg(TINY), out)
    finally:
        holder.release()
    assert sorted(p.name for p in out.iterdir()) == [".lock"]
