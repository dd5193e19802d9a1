"""Capture layout I/O: writer -> loader round trip, resume and crash safety (small fake arrays)."""

import os

import numpy as np
import pytest
import torch

from moremouse.body.base import PoseParams
from moremouse.cameras import dannce_like_rig
from moremouse.capture import CaptureSequence, CaptureWriter, write_preview
from moremouse.capture.layout import expand_ranges, frame_ranges

W, H = 24, 20


def _cams():
    return dannce_like_rig().resized(W, H)


def _frame(f, C=6, seed=0):
    g = np.random.default_rng(1000 * seed + f)
    imgs = g.random((C, H, W, 3)).astype(np.float32)
    masks = (g.random((C, H, W, 1)) > 0.5).astype(np.float32)
    pose = PoseParams(torch.randn(1, 5, 3), torch.randn(1, 2), torch.randn(1, 3), torch.randn(1, 3), torch.ones(1, 1))
    params = pose.to_numpy_dict()
    params["vertices"] = g.random((7, 3)).astype(np.float32)
    return imgs, masks, params


def _writer(root, T=3, settings=None):
    return CaptureWriter(root, _cams(), {"num_frames": T, "fps": 100.0, "source": "test"},
                         settings or {"seed": 0}, mesh={"faces": np.array([[0, 1, 2]])})


def _no_temp(root):
    return [os.path.join(d, n) for d, _, ns in os.walk(root) for n in ns if n.startswith(".")]


def test_round_trip(tmp_path):
    w = _writer(tmp_path / "cap")
    frames = {f: _frame(f) for f in range(3)}
    for f, (im, m, p) in frames.items():
        w.write_frame(f, im, m, p)
    w.write_summary()
    seq = CaptureSequence(tmp_path / "cap")
    assert len(seq) == 3 and seq.num_cameras == 6 and seq.fps == 100.0
    assert seq.meta["complete_frames"] == [[0, 2]] and seq.meta["units"] == "mm"
    assert torch.allclose(seq.cameras.K, _cams().K)
    fr = seq.frame(1)
    im, m, p = frames[1]
    assert fr["images"].shape == (6, H, W, 3) and fr["masks"].shape == (6, H, W, 1)
    assert (fr["images"].numpy() - im).__abs__().max() <= 0.5 / 255 + 1e-6  # 8-bit quantisation only
    assert np.array_equal(fr["masks"].numpy(), m)
    assert torch.allclose(fr["params"].theta, torch.as_tensor(p["theta"]))
    assert torch.allclose(fr["vertices"], torch.as_tensor(p["vertices"]))
    assert seq.mesh()["faces"].tolist() == [[0, 1, 2]]
    assert not _no_temp(tmp_path)
    # camera subset by name and index, kept in the asked order
    sub = seq.select(cameras=["Camera3", 0])
    assert sub.cameras.names == ["Camera3", "Camera1"]
    assert torch.equal(sub.frame(1)["images"][0], fr["images"][2])
    with pytest.raises(ValueError, match="unknown camera"):
        seq.select(cameras=["nope"])
    out = write_preview(seq, num_frames=2, tile_width=12)
    assert os.path.isfile(out)


def test_incomplete_frames_hidden_and_resumed(tmp_path):
    root = tmp_path / "cap"
    w = _writer(root)
    for f in range(3):
        w.write_frame(f, *_frame(f))
    # simulate a crash in the middle of frame 1's rewrite: delete one of its files
    os.unlink(w.layout.mask("Camera4", 1))
    w2 = _writer(root)
    assert w2.pending() == [1]
    before = {f: [p.stat().st_mtime_ns for p in w2.frame_files(f)] for f in (0, 2)}
    w2.write_frame(1, *_frame(1))
    assert w2.pending() == []
    after = {f: [p.stat().st_mtime_ns for p in w2.frame_files(f)] for f in (0, 2)}
    assert before == after  # complete frames untouched


def test_crash_mid_frame_leaves_no_half_frame(tmp_path, monkeypatch):
    root = tmp_path / "cap"
    w = _writer(root)
    w.write_frame(0, *_frame(0))
    from PIL import Image

    real = Image.Image.save
    calls = {"n": 0}

    def flaky(self, fp, *a, **k):
        calls["n"] += 1
        if calls["n"] == 5:
            raise OSError("disk full (simulated)")
        return real(self, fp, *a, **k)

    monkeypatch.setattr(Image.Image, "save", flaky)
    with pytest.raises(OSError):
        w.write_frame(1, *_frame(1))
    monkeypatch.undo()
    assert not _no_temp(root)
    assert CaptureSequence(root).frame_ids == [0]  # frame 1 has files but no marker
    assert _writer(root).pending() == [1, 2]


def test_stale_temp_files_swept(tmp_path):
    root = tmp_path / "cap"
    w = _writer(root)
    stale = w.layout.image("Camera1", 0).parent / ".000000.png.abc.png"
    stale.parent.mkdir(parents=True, exist_ok=True)
    stale.write_bytes(b"half")
    _writer(root)
    assert not stale.exists()


def test_resume_refuses_other_settings(tmp_path):
    _writer(tmp_path / "cap", settings={"seed": 0})
    with pytest.raises(ValueError, match="other settings"):
        _writer(tmp_path / "cap", settings={"seed": 1})
    with pytest.raises(ValueError, match="num_frames"):
        _writer(tmp_path / "cap2", T=0)


def test_bad_input(tmp_path):
    w = _writer(tmp_path / "cap")
    im, m, p = _frame(0)
    with pytest.raises(ValueError, match=r"\(C,H,W,3\)"):
        w.write_frame(0, im[:, :5], m, p)
    with pytest.raises(ValueError, match="outside"):
        w.write_frame(7, im, m, p)
    with pytest.raises(FileNotFoundError, match="capture.json"):
        CaptureSequence(tmp_path / "missing")
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "capture.json").write_text('{"format": "x"}')
    with pytest.raises(ValueError, match="not a moremouse capture"):
        CaptureSequence(tmp_path / "other")


def test_unwritable_dir(tmp_path):
    blocker = tmp_path / "a_file"
    blocker.write_text("x")  # a folder cannot be created below a file, even as root
    with pytest.raises(ValueError, match="not writable"):
        _writer(blocker / "cap")


def test_ranges():
    assert frame_ranges([5, 0, 1, 2, 6, 9]) == [[0, 2], [5, 6], [9, 9]]
    assert expand_ranges(frame_ranges([3, 4, 8])) == [3, 4, 8]
