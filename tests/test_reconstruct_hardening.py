"""moremouse-reconstruct against bad input and concurrency (issue #22): calibrations checked once before
any frame (NaN / singular K, a missing view), device and camera ranges, one run at a time per ``out``
(a second is refused and never removes the first's partial frames), an unwritable ``out``, resumed
runs equal to uninterrupted ones (GrabCut seeded per frame), decompression bombs and video errors in
one line."""

import json
import os
import signal
import subprocess
import sys

import numpy as np
import pytest
import torch
from PIL import Image

from moremouse.errors import ConfigError, InputError, RunDirError
from moremouse.reconstruct.runner import run_reconstruction
from test_reconstruct import blob_image, config, ellipsoid_net, save_ckpt
from test_reconstruct_segmenters import mottled_scene

pytestmark = pytest.mark.usefixtures("one_thread")


@pytest.fixture(scope="module")
def ckpt(tmp_path_factory):
    return save_ckpt(ellipsoid_net(), tmp_path_factory.mktemp("run") / "checkpoints" / "last.ckpt")


@pytest.fixture
def photo(tmp_path):
    Image.fromarray(blob_image()[0]).save(tmp_path / "m.png")
    return tmp_path / "m.png"


def _calibration(tmp_path, spoil=None):
    from moremouse.cameras import Cameras
    from moremouse.cameras.rigs import look_at

    R, t = look_at(torch.tensor([[400.0, -300.0, 250.0]]), torch.tensor([0.0, 0.0, 30.0]))
    K = torch.tensor([[[900.0, 0, 320], [0, 900.0, 240], [0, 0, 1]]])
    if spoil == "nan":
        K[0, 0, 0] = float("nan")
    elif spoil == "singular":
        K[0, 2, 2] = 0.0
    path = tmp_path / f"cameras_{spoil}.json"
    Cameras(K, R, t, 160, 120, None, ["cam0"]).save(str(path))
    return path


# -- calibrations, device, camera ranges: before any work ----------------------------------------------
@pytest.mark.parametrize("spoil, message", [("nan", "K is not finite"), ("singular", "K is singular")])
def test_a_bad_calibration_is_refused_before_any_frame(ckpt, photo, tmp_path, spoil, message):
    out = tmp_path / "out"
    cfg = config(ckpt, photo, out, camera={"calibration": str(_calibration(tmp_path, spoil)), "view": "cam0"})
    with pytest.raises(InputError, match=message):
        run_reconstruction(cfg)
    assert not out.exists()  # no frame.json with bare NaN, no folder at all


def test_a_missing_view_is_refused_before_any_frame(ckpt, photo, tmp_path):
    out = tmp_path / "out"
    cfg = config(ckpt, photo, out, camera={"calibration": str(_calibration(tmp_path)), "view": "cam9"})
    with pytest.raises(ConfigError, match="camera.view 'cam9' is not in"):
        run_reconstruction(cfg)  # was: every frame failed (exit status 1) after the work
    assert not out.exists()


@pytest.mark.parametrize("over, message", [
    ({"device": "tpu"}, "device must be cpu, cuda or cuda:N, got 'tpu'"),
    ({"camera": {"elevation_deg": float("inf")}}, "camera.elevation_deg must be a number >= -90 and <= 90, got inf"),
    ({"camera": {"azimuth_deg": float("nan")}}, "camera.azimuth_deg must be a number, got nan"),
    ({"mesh": {"level": float("nan")}}, "mesh.level must be a number > 0, got nan"),
    ({"mesh": {"resolution": 100000}}, "mesh.resolution must be an integer >= 8 and <= 1024"),
    ({"views": {"resolution": 0}}, "views.resolution must be an integer >= 8"),
    ({"stride": 0}, "stride must be an integer >= 1, got 0"),
    ({"unknown_key": 1}, "unknown key unknown_key for moremouse-reconstruct"),
])
def test_bad_settings_are_one_line_before_any_work(ckpt, photo, tmp_path, over, message):
    out = tmp_path / "out"
    with pytest.raises(ConfigError) as info:
        run_reconstruction(config(ckpt, photo, out, **over))
    assert message in str(info.value) and "\n" not in str(info.value)
    assert not out.exists()


def test_mesh_level_nan_is_refused_on_dmtet_too():
    from moremouse.reconstruct.mesh import MeshConfig

    with pytest.raises(ConfigError, match="mesh.level must be a number > 0, got nan"):
        MeshConfig(level=float("nan"))  # the DMTet path never reads the level: the config refuses it


@pytest.mark.parametrize("kind", ["file", "below_a_file"])
def test_an_out_that_cannot_be_a_folder_is_refused_before_any_work(ckpt, photo, tmp_path, kind):
    blocker = tmp_path / "blocker"
    blocker.write_text("mine")
    out = blocker if kind == "file" else blocker / "out"
    with pytest.raises(RunDirError, match="is not writable") as info:
        run_reconstruction(config(ckpt, photo, out))
    assert "is a file, not a folder" in str(info.value)
    assert blocker.read_text() == "mine"


def unwritable_folder(tmp_path):
    """A folder this process cannot create files in (root ignores permission bits: /sys then)."""
    if os.geteuid() == 0:
        if not os.path.isdir("/sys"):
            pytest.skip("running as root without /sys: no unwritable folder to test with")
        return "/sys/moremouse-test"
    d = tmp_path / "ro"
    d.mkdir()
    d.chmod(0o555)
    return d / "out"


def test_an_unwritable_out_is_refused_before_any_work(ckpt, photo, tmp_path):
    with pytest.raises(RunDirError, match="is not writable"):
        run_reconstruction(config(ckpt, photo, unwritable_folder(tmp_path)))


# -- one run per out -----------------------------------------------------------------------------------
def test_a_second_run_into_a_held_out_is_refused_and_touches_nothing(ckpt, photo, tmp_path):
    from moremouse.utils.output_folders import FolderLock

    out = tmp_path / "out"
    first = run_reconstruction(config(ckpt, photo, out))
    assert first["ok"] == 1
    partial = out / ".n.partial-1"  # a frame the holder is writing (pid 1 is alive)
    partial.mkdir()
    before = sorted(p.name for p in out.iterdir())
    holder = FolderLock(out, "moremouse-reconstruct").acquire()  # as a running moremouse-reconstruct holds it
    try:
        with pytest.raises(RunDirError, match="in use by another moremouse-reconstruct"):
            run_reconstruction(config(ckpt, photo, out))
    finally:
        holder.release()
    assert sorted(p.name for p in out.iterdir()) == before
    assert partial.is_dir()  # the refused run swept nothing


def test_two_concurrent_cli_runs_into_one_out_do_not_both_run(ckpt, tmp_path):
    """A second run started while the first holds ``out`` is refused in one line (exit status 2) and
    removes nothing of the first's; the first then reconstructs every frame. The first is paused
    (SIGSTOP) once it holds the folder, so the two surely overlap."""
    import time

    src = tmp_path / "frames"
    src.mkdir()
    for k in range(3):
        Image.fromarray(blob_image()[0]).save(src / f"f{k}.png")
    out = tmp_path / "out"
    env = dict(os.environ, OMP_NUM_THREADS="1")
    env.pop("HYDRA_FULL_ERROR", None)
    cmd = [sys.executable, "-m", "moremouse.cli.reconstruct", f"ckpt_path={ckpt}", f"input={src}", f"out={out}",
           "progress=false", "mesh.resolution=32", "mesh.coarse=12", "views.resolution=32"]
    first = subprocess.Popen([*cmd, f"hydra.run.dir={tmp_path / 'h1'}"], stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True, env=env)
    try:
        deadline = time.time() + 300
        while not ((out / ".lock").is_file() and f"pid {first.pid} " in (out / ".lock").read_text()):
            assert first.poll() is None and time.time() < deadline, "the first run never took the folder"
            time.sleep(0.05)
        first.send_signal(signal.SIGSTOP)
        held = sorted(p.name for p in out.iterdir())
        second = subprocess.run([*cmd, f"hydra.run.dir={tmp_path / 'h2'}"], capture_output=True, text=True,
                                env=env, timeout=300)
        assert sorted(p.name for p in out.iterdir()) == held  # nothing of the first's removed or added
    finally:
        first.send_signal(signal.SIGCONT)
    code, _, err = first.wait(timeout=600), *first.communicate()
    assert second.returncode == 2, second.stderr[-2000:]
    lines = [ln for ln in second.stderr.splitlines() if ln.startswith("error:")]
    assert len(lines) == 1 and "in use by another moremouse-reconstruct" in lines[0], second.stderr[-2000:]
    assert f"pid {first.pid} " in lines[0]
    assert code == 0, err[-2000:]
    frames = json.loads((out / "frames.json").read_text())["frames"]
    assert [f["status"] for f in frames] == ["ok", "ok", "ok"]


def test_sweep_partials_keeps_a_live_process_partial_folder(tmp_path):
    from moremouse.reconstruct.runs import sweep_partials

    live = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        dead = subprocess.Popen([sys.executable, "-c", "pass"])
        dead.wait()
        for name in (f".a.partial-{live.pid}", f".b.partial-{dead.pid}", f".c.partial-{os.getpid()}"):
            (tmp_path / name).mkdir()
            (tmp_path / name / "mesh.obj").write_text("v 0 0 0\n")
        assert sweep_partials(tmp_path) == 2
        assert sorted(p.name for p in tmp_path.iterdir()) == [f".a.partial-{live.pid}"]
    finally:
        live.send_signal(signal.SIGKILL)
        live.wait()
    assert sweep_partials(tmp_path) == 1 and not list(tmp_path.iterdir())  # once its process is gone


# -- resumed equals uninterrupted ----------------------------------------------------------------------
def test_identical_frames_and_a_resumed_folder_get_the_same_masks(ckpt, tmp_path):
    src = tmp_path / "frames"
    src.mkdir()
    img = mottled_scene()
    for name in ("a", "b", "c"):
        Image.fromarray(img).save(src / f"{name}.png")
    full = run_reconstruction(config(ckpt, src, tmp_path / "full"))
    assert full["ok"] == 3
    masks = {n: np.asarray(Image.open(tmp_path / "full" / n / "mask.png")) for n in "abc"}
    assert all(np.array_equal(masks["a"], masks[n]) for n in "bc")
    # the last frame alone (as a resumed run does it, after other frames were segmented in this process)
    resumed = run_reconstruction(config(ckpt, src, tmp_path / "single", pattern="c.png"))
    assert resumed["ok"] == 1
    assert np.array_equal(np.asarray(Image.open(tmp_path / "single" / "c" / "mask.png")), masks["c"])
    rec_full = json.loads((tmp_path / "full" / "c" / "frame.json").read_text())["mesh"]
    rec_single = json.loads((tmp_path / "single" / "c" / "frame.json").read_text())["mesh"]
    assert rec_full["vertices"] == rec_single["vertices"] and rec_full["faces"] == rec_single["faces"]


# -- images and videos ---------------------------------------------------------------------------------
def test_a_decompression_bomb_is_one_line(tmp_path, monkeypatch):
    from PIL import Image as PILImage

    from moremouse.reconstruct.inputs import read_mask, read_photo

    Image.fromarray(np.zeros((100, 100, 3), np.uint8)).save(tmp_path / "big.png")
    monkeypatch.setattr(PILImage, "MAX_IMAGE_PIXELS", 1000)  # 10000 pixels > 2 x the limit: PIL's error
    for read, what in ((read_photo, "image"), (read_mask, "mask")):
        with pytest.raises(InputError, match=f"{what} .*big.png is too large to read safely") as info:
            read(tmp_path / "big.png")
        assert "\n" not in str(info.value)


def test_video_errors_name_the_reason_without_ffmpeg_banner(tmp_path):
    from moremouse.reconstruct.inputs import iter_video

    bad = tmp_path / "broken.mp4"
    bad.write_bytes(np.random.default_rng(0).integers(0, 256, 4000, dtype=np.uint8).tobytes())
    with pytest.raises(InputError) as info:
        list(iter_video(bad))
    msg = str(info.value)
    assert msg.startswith(f"cannot decode video {bad}: ") and "\n" not in msg
    for banner in ("ffmpeg version", "configuration:", "built with", "libavutil", "=== stderr ==="):
        assert banner not in msg, msg
    assert "Invalid data" in msg or "moov atom" in msg, msg
    assert msg.rstrip()[-1] not in ",(" and len(msg) < 700


def test_video_reason_keeps_whole_sentences():
    from moremouse.reconstruct.inputs import video_error_reason

    long = ("Could not load meta information: x.mp4 has no moov atom (its index). The recording was probably "
            "interrupted before it was written, for example because the camera lost power or the card was removed. "
            "The video data may still be in the file. " * 3)
    exc = OSError(long + "\n=== stderr ===\n\nffmpeg version n9 Copyright (c) 2000-2026\n  built with gcc\n"
                  "  configuration: --enable-gpl\n  libavutil      61.  1.102\n[in#0 @ 0x55] moov atom not found\n"
                  "Error opening input files: Invalid data found when processing input\n")
    reason = video_error_reason(exc)
    head = reason.split("; ffmpeg: ")[0]
    assert head.endswith("The video data may still be in the file")  # cut after a whole sentence
    assert "ffmpeg version" not in reason
    assert reason.endswith("Error opening input files: Invalid data found when processing input")
