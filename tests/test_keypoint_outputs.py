"""Keypoint outputs of moremouse-reconstruct (moremouse.reconstruct.keypoint_outputs, .smoothing):
the frame.json entry and its round trip, the per-frame CSV and picture, the per-run CSV / DANNCE .mat
/ SLEAP .slp read back with scipy.io, sleap_io and csv, the Savitzky–Golay smoother, bad input, and a
run whose frames carry keypoints (the network pipeline replaced by a stand-in, so it takes seconds)."""

import csv
import json
import logging
import math
import sys
import types
from pathlib import Path

import numpy as np
import pytest
import torch
from PIL import Image
from scipy.io import loadmat
from scipy.signal import savgol_filter

from moremouse.body.keypoints import MOUSE22_BONES, MOUSE22_NAMES
from moremouse.errors import ConfigError, InputError
from moremouse.reconstruct.config import ReconstructConfig
from moremouse.reconstruct.keypoint_outputs import (SCENE_UNITS, draw_keypoints, keypoints_from_json, keypoints_json,
                                                    write_frame_keypoints, write_run_keypoints)
from moremouse.reconstruct.pipeline import FramePipeline
from moremouse.reconstruct.runner import Run
from moremouse.reconstruct.smoothing import SavitzkyGolay

pytestmark = pytest.mark.usefixtures("one_thread")
N = len(MOUSE22_NAMES)


def record(seed=0, mm=True, visible=True, shift=0.0, size=(90, 120)):
    """A record in the estimator's format: keypoints spread over the photo, 12 px apart at least."""
    rng = np.random.default_rng(seed)
    scene = rng.normal(size=(N, 3)) * 0.2 + shift
    h, w = size
    grid = np.stack(np.meshgrid(np.arange(6), np.arange(4)), -1).reshape(-1, 2)[:N]
    uv = 8.5 + grid * [w / 6.5, h / 4.5] + rng.uniform(-1, 1, size=(N, 2)) + shift
    return {"names": list(MOUSE22_NAMES), "scene": scene, "camera_frame": scene + [0.0, 0.0, 2.2],
            "world_mm": scene * 180.0 + 30.0 if mm else None, "image_px": uv,
            "visible": (np.arange(N) % 5 != 1) if visible else None}


def read_csv(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


# -- the frame.json entry ----------------------------------------------------------------------------
def test_json_round_trip_with_units_and_missing_values():
    kp = record()
    kp["scene"][3, 1] = np.nan  # a coordinate that was not estimated
    entry = keypoints_json(kp)
    text = json.dumps(entry, allow_nan=False)  # standard JSON: NaN written as null
    assert entry["units"] == "mm" and entry["xyz"] == "world_mm" and entry["scene"][3][1] is None
    back = keypoints_from_json(json.loads(text))
    for key in ("scene", "camera_frame", "world_mm", "image_px"):
        np.testing.assert_array_equal(back[key], np.asarray(kp[key], np.float64))  # exact, NaN in place
    np.testing.assert_array_equal(back["visible"], kp["visible"])
    assert back["names"] == list(MOUSE22_NAMES)
    assert keypoints_json(entry) == entry  # its JSON form is accepted and comes back the same
    plain = keypoints_json(record(mm=False, visible=False))
    assert plain["units"] == SCENE_UNITS and plain["xyz"] == "scene"
    assert plain["world_mm"] is None and plain["visible"] is None
    lists = keypoints_json({k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in record().items()})
    assert lists == keypoints_json(record())  # nested lists are as good as arrays


def _bad(kp=None, **over):
    kp = dict(record() if kp is None else kp)
    kp.update(over)
    return kp


@pytest.mark.parametrize("kp, message", [
    (_bad(scene=np.zeros((21, 3))), r"'scene' must be a \(22, 3\) array, got shape \(21, 3\)"),
    (_bad(image_px=np.zeros((22, 3))), r"'image_px' must be a \(22, 2\) array"),
    (_bad(world_mm=np.zeros(66)), r"'world_mm' must be a \(22, 3\) array, got shape \(66,\)"),
    (_bad(camera_frame=None), "'camera_frame' is missing"),
    (_bad(scene=np.full((22, 3), np.inf)), "infinite values"),
    (_bad(scene=[["a"] * 3] * 22), "array of numbers"),
    (_bad(names=list(reversed(MOUSE22_NAMES))), "MOUSE22 names in order"),
    (_bad(names=None), "MOUSE22 names in order"),
    (_bad(visible=np.ones(21, bool)), r"'visible' must be \(22,\) booleans"),
    (_bad(visible=np.full(22, 0.5)), r"'visible' must be \(22,\) booleans"),
    ("not a record", "expected a dict"),
    ({"format": "other/1"}, "is not 'moremouse-keypoints/1'"),
])
def test_bad_records_are_one_line_input_errors(kp, message):
    with pytest.raises(InputError, match=message) as e:
        keypoints_json(kp)
    assert "\n" not in str(e.value)


def test_bad_run_arguments_are_one_line_input_errors(tmp_path):
    cases = [
        (dict(frames=[]), "frames is empty"),
        (dict(frames=[("a", record()), ("a", None)]), "unique, repeated: a"),
        (dict(frames=[(3, record())]), "non-empty str id"),
        (dict(frames=[("a", record()), ("b", record(1))], indices=[4, 2]), "time order: index 2 follows 4"),
        (dict(frames=[("a", record())], indices=[-1]), "non-negative integers"),
        (dict(frames=[("a", record()), ("b", None)], source=["one.png"]), "one image path per frame"),
        (dict(frames=[("a", _bad(scene=np.zeros((3, 3))))]), "keypoints of frame a: 'scene'"),
    ]
    for kwargs, message in cases:
        with pytest.raises(InputError, match=message) as e:
            write_run_keypoints(tmp_path, **kwargs)
        assert "\n" not in str(e.value)
    assert list(tmp_path.iterdir()) == []  # refused before anything was written
    with pytest.raises(InputError, match=r"\(H, W, 3\) uint8"):
        write_frame_keypoints(tmp_path, record(), np.zeros((9, 9, 3), np.float32))


# -- one frame ---------------------------------------------------------------------------------------
def test_frame_csv_and_picture(tmp_path):
    kp = record()
    src = np.full((90, 120, 3), 128, np.uint8)
    files = write_frame_keypoints(tmp_path / "f", kp, src)
    assert {p.name for p in files.values()} == {"keypoints.csv", "keypoints.png"}
    rows = read_csv(files["keypoints_csv"])
    assert [r["name"] for r in rows] == list(MOUSE22_NAMES) and {r["units"] for r in rows} == {"mm"}
    got = np.array([[float(r[c]) for c in "xyzuv"] for r in rows])
    np.testing.assert_array_equal(got, np.hstack([kp["world_mm"], kp["image_px"]]))
    assert [r["visible"] for r in rows] == [str(int(v)) for v in kp["visible"]]
    png = np.asarray(Image.open(files["keypoints_png"]).convert("RGB"))
    assert png.shape == src.shape
    # no calibration: the scene coordinates, in scene units, visibility unknown
    rows = read_csv(write_frame_keypoints(tmp_path / "g", record(mm=False, visible=False), src)["keypoints_csv"])
    assert {r["units"] for r in rows} == {SCENE_UNITS} and {r["visible"] for r in rows} == {""}
    assert float(rows[0]["x"]) == record()["scene"][0, 0]


def test_drawing_marks_the_keypoints_and_only_there():
    kp = record()
    src = np.full((90, 120, 3), 128, np.uint8)
    uv = kp["image_px"].copy()
    uv[5] = np.nan  # not estimated: not drawn, no error
    out = draw_keypoints(src, uv, kp["visible"])
    assert out.shape == src.shape and out.dtype == np.uint8
    for i in range(N):
        if i == 5:
            continue
        u, v = uv[i]
        r = 3  # the marker radius at this size
        patch = out[int(v) - r:int(v) + r + 1, int(u) - r:int(u) + r + 1].astype(int)
        assert (np.abs(patch - 128).sum(-1) > 0).any(), MOUSE22_NAMES[i]
        if kp["visible"][i]:  # a filled disc in the side colour at the keypoint
            assert (out[int(v), int(u)] != 128).any(), MOUSE22_NAMES[i]
    changed = np.abs(out.astype(int) - src).sum(-1) > 0
    near = np.zeros_like(changed)
    yy, xx = np.mgrid[:90, :120]
    for a, b in MOUSE22_BONES:  # everything drawn lies within a few pixels of a bone or a keypoint
        if np.isfinite(uv[[a, b]]).all():
            p, q = uv[a] - 0.5, uv[b] - 0.5
            t = np.clip(((xx - p[0]) * (q - p)[0] + (yy - p[1]) * (q - p)[1]) / max(np.sum((q - p) ** 2), 1e-9), 0, 1)
            near |= np.hypot(xx - p[0] - t * (q - p)[0], yy - p[1] - t * (q - p)[1]) <= 4.5
    assert changed.any() and not (changed & ~near).any()
    np.testing.assert_array_equal(out[~near], src[~near])


# -- the run files -----------------------------------------------------------------------------------
def _run_frames():
    return [(f"frame_{2 * i:06d}", record(i, shift=0.01 * i) if i != 2 else None) for i in range(5)]


def test_run_files_round_trip_csv_mat_slp(tmp_path):
    sio = pytest.importorskip("sleap_io")
    frames = _run_frames()
    video = tmp_path / "session.mp4"
    files = write_run_keypoints(tmp_path / "out", frames, source=video, indices=[0, 2, 4, 6, 8])
    assert {p.name for p in files.values()} == {"keypoints.csv", "keypoints_smoothed.csv", "keypoints_dannce.mat",
                                                 "keypoints.slp", "keypoints_info.json"}
    xyz = np.stack([kp["world_mm"] if kp else np.full((N, 3), np.nan) for _, kp in frames])
    uv = np.stack([kp["image_px"] if kp else np.full((N, 2), np.nan) for _, kp in frames])
    # csv
    rows = read_csv(files["keypoints_csv"])
    assert len(rows) == 5 * N and rows[0]["frame"] == "frame_000000" and rows[N]["index"] == "2"
    got = np.array([[float(r[c]) for c in "xyzuv"] for r in rows]).reshape(5, N, 5)
    np.testing.assert_array_equal(got, np.concatenate([xyz, uv], -1))  # NaN rows for the frame without keypoints
    assert {r["visible"] for r in rows[2 * N:3 * N]} == {""} and {r["units"] for r in rows} == {"mm"}
    # DANNCE .mat
    m = loadmat(files["keypoints_dannce_mat"])
    assert m["pred"].shape == (5, 3, N)
    np.testing.assert_array_equal(m["pred"], xyz.transpose(0, 2, 1))
    assert np.isnan(m["pred"][2]).all() and m["pred_smoothed"].shape == (5, 3, N)
    np.testing.assert_array_equal(m["sampleID"].ravel(), [0, 2, 4, 6, 8])
    assert [str(x[0]) for x in m["joint_names"].ravel()] == list(MOUSE22_NAMES)
    assert [str(x[0]) for x in m["frame_names"].ravel()] == [f for f, _ in frames]
    np.testing.assert_array_equal(m["joints_idx"] - 1, MOUSE22_BONES)
    assert str(m["units"][0]) == "mm" and str(m["coordinates"][0]) == "world_mm"
    sm = m["smoothing"][0, 0]
    assert str(sm["filter"][0]) == "savitzky_golay" and sm["window"].item() == 7 and sm["degree"].item() == 2
    # SLEAP
    labels = sio.load_slp(str(files["keypoints_slp"]), open_videos=False)
    sk = labels.skeletons[0]
    assert sk.node_names == list(MOUSE22_NAMES) and [tuple(e) for e in sk.edge_inds] == list(MOUSE22_BONES)
    assert ("left_paw", "right_paw") in [tuple(s) for s in sk.symmetry_names]
    assert len(labels.videos) == 1 and labels.videos[0].filename == str(video.resolve())
    assert [lf.frame_idx for lf in labels] == [0, 2, 6, 8]
    for lf, f in zip(labels, (0, 1, 3, 4)):
        pts = lf.instances[0].points
        np.testing.assert_allclose(pts["xy"], uv[f] - 0.5)  # SLEAP: pixel centres on integers
        np.testing.assert_array_equal(pts["visible"], frames[f][1]["visible"])
    info = json.loads(files["keypoints_info_json"].read_text())
    assert info["units"] == "mm" and info["frames"] == 5 and info["frames_with_keypoints"] == 4
    assert info["smoothing"]["window"] == 7 and info["smoothing"]["half_power_cycles_per_sample"] == pytest.approx(0.16)
    # the smoothed file: same layout, the smoother's numbers, NaN kept for the frame without keypoints
    srows = read_csv(files["keypoints_smoothed_csv"])
    sg = np.array([[float(r[c]) for c in "xyz"] for r in srows]).reshape(5, N, 3)
    np.testing.assert_allclose(sg, SavitzkyGolay()(xyz))
    np.testing.assert_array_equal(sg, m["pred_smoothed"].transpose(0, 2, 1))
    assert np.isnan(sg[2]).all() and np.isfinite(sg[[0, 1, 3, 4]]).all()


def test_slp_of_image_files_and_scene_units(tmp_path):
    sio = pytest.importorskip("sleap_io")
    frames = [("a", record(0, mm=False)), ("b", None), ("c", record(2, mm=True))]  # mixed: scene units for all
    images = [tmp_path / f"{f}.png" for f, _ in frames]
    files = write_run_keypoints(tmp_path / "out", frames, source=images, smooth=False)
    assert "keypoints_smoothed_csv" not in files and not (tmp_path / "out" / "keypoints_smoothed.csv").exists()
    m = loadmat(files["keypoints_dannce_mat"])
    assert "pred_smoothed" not in m and str(m["units"][0]) == SCENE_UNITS
    np.testing.assert_array_equal(m["pred"][2], record(2)["scene"].T)
    labels = sio.load_slp(str(files["keypoints_slp"]), open_videos=False)
    assert labels.videos[0].filename == [str(p.resolve()) for p in images]
    assert [lf.frame_idx for lf in labels] == [0, 2]  # positions in the image list


def test_no_keypoints_writes_nothing_and_one_frame_is_not_smoothed(tmp_path):
    assert write_run_keypoints(tmp_path / "none", [("a", None), ("b", None)]) == {}
    assert not (tmp_path / "none").exists()
    files = write_run_keypoints(tmp_path / "one", [("a", record())], source=[tmp_path / "a.png"])
    assert "keypoints_smoothed_csv" not in files and "keypoints_csv" in files


def test_without_sleap_io_only_the_slp_is_skipped(tmp_path, monkeypatch, caplog):
    monkeypatch.setitem(sys.modules, "sleap_io", None)  # import sleap_io -> ImportError
    with caplog.at_level(logging.WARNING, logger="moremouse.reconstruct"):
        files = write_run_keypoints(tmp_path, _run_frames(), source=tmp_path / "v.mp4")
    assert "keypoints_slp" not in files and not (tmp_path / "keypoints.slp").exists()
    assert {"keypoints_csv", "keypoints_dannce_mat", "keypoints_smoothed_csv"} <= set(files)
    lines = [r.getMessage() for r in caplog.records if "keypoints.slp skipped" in r.getMessage()]
    assert len(lines) == 1 and "sleap-io is not installed" in lines[0] and "\n" not in lines[0]


# -- smoothing ---------------------------------------------------------------------------------------
def test_smoother_reduces_noise_keeps_polynomials_and_matches_savgol():
    rng = np.random.default_rng(1)
    t = np.arange(300.0)
    clean = np.stack([np.sin(t / 9.0), np.cos(t / 13.0) * 2.0, 0.01 * t], -1)[:, None, :] * np.ones((1, N, 1))
    noisy = clean + 0.05 * rng.standard_normal(clean.shape)
    f = SavitzkyGolay()
    out = f(noisy)
    assert out.shape == noisy.shape
    rms = lambda a: float(np.sqrt(np.mean((a - clean) ** 2)))  # noqa: E731
    assert rms(out) < 0.7 * rms(noisy)
    # interior: the classic Savitzky–Golay filter
    np.testing.assert_allclose(out[3:-3], savgol_filter(noisy, 7, 2, axis=0)[3:-3], atol=1e-12)
    const = np.full((40, N, 3), 3.25)
    np.testing.assert_allclose(f(const), const, rtol=0, atol=1e-12)
    quad = (0.5 * t[:40] ** 2 - 3 * t[:40] + 1)[:, None]  # degree 2: unchanged, ends included
    np.testing.assert_allclose(f(quad), quad, rtol=1e-10)
    with pytest.raises(ConfigError, match="odd number"):
        SavitzkyGolay(window=8)
    with pytest.raises(ConfigError, match="degree"):
        SavitzkyGolay(window=5, degree=5)
    with pytest.raises(InputError, match="infinite"):
        f(np.array([1.0, np.inf, 2.0]))


def test_smoother_with_missing_samples():
    rng = np.random.default_rng(2)
    t = np.arange(120.0)
    clean = np.sin(t / 8.0)[:, None] * np.ones((1, 4))
    noisy = clean + 0.05 * rng.standard_normal(clean.shape)
    noisy[40:43] = np.nan  # failed frames
    noisy[70, 1] = np.nan  # one keypoint missing
    out = SavitzkyGolay()(noisy)
    np.testing.assert_array_equal(np.isnan(out), np.isnan(noisy))  # gaps stay gaps, nothing else is lost
    ok = np.isfinite(noisy)
    assert np.sqrt(np.mean((out[ok] - clean[ok]) ** 2)) < 0.75 * np.sqrt(np.mean((noisy[ok] - clean[ok]) ** 2))
    const = np.full((12, 2), -1.5)
    const[[2, 3, 4, 5, 6, 8]] = np.nan  # few samples left in some windows: lower degree, still exact
    np.testing.assert_allclose(SavitzkyGolay()(const)[np.isfinite(const)], -1.5, atol=1e-12)
    np.testing.assert_array_equal(SavitzkyGolay()(np.array([[4.0], [np.nan]])), [[4.0], [np.nan]])


# -- a run whose frames carry keypoints ---------------------------------------------------------------
class StandInNet(torch.nn.Module):
    """What Run needs of a network before any frame (the pipeline itself is replaced)."""

    def __init__(self):
        super().__init__()
        self.w = torch.nn.Parameter(torch.zeros(1))
        self.encoder = types.SimpleNamespace(image_size=32)
        self.renderer = types.SimpleNamespace()


def _stand_in_run(with_keypoints):
    def run(self, rgb, mask, folder, timer):
        (folder / "mesh.obj").write_text("v 0 0 0\n")
        res = {"outputs": ["mesh.obj"]}
        if with_keypoints:
            kp = record(shift=float(rgb[0, 0, 0]) / 255.0, size=rgb.shape[:2])
            files = write_frame_keypoints(folder, kp, rgb)
            res.update(keypoints=kp, outputs=sorted(["mesh.obj", *(p.name for p in files.values())]))
        return res
    return run


def _folder(tmp_path, n=4):
    src = tmp_path / "imgs"
    src.mkdir()
    for i in range(n):
        Image.fromarray(np.full((60, 80, 3), 40 + 20 * i, np.uint8)).save(src / f"f{i}.png")
    Image.fromarray(np.full((60, 80), 255, np.uint8)).save(tmp_path / "mask.png")
    return src


def _cfg(inp, out, mask, **over):
    return ReconstructConfig.from_any({"input": str(inp), "out": str(out), "mask": str(mask), "progress": False,
                                       **over})


RUN_FILES = {"keypoints.csv", "keypoints_smoothed.csv", "keypoints_dannce.mat", "keypoints.slp", "keypoints_info.json"}


def test_a_folder_run_with_keypoints_gets_the_run_files_also_on_resume(tmp_path, monkeypatch):
    pytest.importorskip("sleap_io")
    monkeypatch.setattr(FramePipeline, "run", _stand_in_run(True))
    src, out = _folder(tmp_path), tmp_path / "out"
    (src / "f2.png").write_bytes(b"\x89PNG broken")  # a failed frame: NaN rows
    s = Run(_cfg(src, out, tmp_path / "mask.png"), net=StandInNet())()
    assert (s["ok"], s["failed"]) == (3, 1)
    assert {Path(p).name for p in s["keypoint_files"].values()} == RUN_FILES
    assert RUN_FILES <= {p.name for p in out.iterdir()}
    frame = json.loads((out / "f1" / "frame.json").read_text())
    assert frame["keypoints"]["format"] == "moremouse-keypoints/1" and "keypoints.png" in frame["outputs"]
    assert json.loads((out / "frames.json").read_text())["keypoint_files"] == sorted(RUN_FILES)
    first = read_csv(out / "keypoints.csv")
    assert [r["frame"] for r in first[::N]] == ["f0", "f1", "f2", "f3"]
    assert all(math.isnan(float(r["x"])) for r in first[2 * N:3 * N])
    np.testing.assert_array_equal([float(r["u"]) for r in first[N:2 * N]],
                                  np.asarray(record(shift=60 / 255.0, size=(60, 80))["image_px"])[:, 0])
    # resume: every complete frame is skipped, the run files come back from the frame.json files
    for name in RUN_FILES:
        (out / name).unlink()
    (src / "f2.png").unlink()
    monkeypatch.setattr(FramePipeline, "run", lambda *a: pytest.fail("a complete frame was reconstructed again"))
    s2 = Run(_cfg(src, out, tmp_path / "mask.png"), net=StandInNet())()
    assert (s2["skipped"], s2["ok"]) == (3, 0)
    again = read_csv(out / "keypoints.csv")
    assert [r["frame"] for r in again[::N]] == ["f0", "f1", "f3"]
    assert [r["index"] for r in again[::N]] == ["0", "1", "2"]  # a folder's frames: positions in this run
    drop = lambda rows: [{k: v for k, v in r.items() if k != "index"} for r in rows]  # noqa: E731
    assert drop(again[N:]) == drop([r for r in first if r["frame"] in ("f1", "f3")])  # the numbers of frame.json
    assert RUN_FILES <= {p.name for p in out.iterdir()}


def test_a_run_without_keypoints_writes_no_keypoint_files(tmp_path, monkeypatch):
    monkeypatch.setattr(FramePipeline, "run", _stand_in_run(False))
    src, out = _folder(tmp_path, n=2), tmp_path / "out"
    s = Run(_cfg(src, out, tmp_path / "mask.png"), net=StandInNet())()
    assert s["ok"] == 2 and s["keypoint_files"] == {}
    assert not any(p.name.startswith("keypoints") for p in out.iterdir())
    assert "keypoint_files" not in json.loads((out / "frames.json").read_text())


def test_a_video_run_names_the_video_and_its_frame_indices(tmp_path, monkeypatch):
    import imageio.v3 as iio

    sio = pytest.importorskip("sleap_io")
    monkeypatch.setattr(FramePipeline, "run", _stand_in_run(True))
    frames = np.stack([np.full((32, 48, 3), 30 + 30 * i, np.uint8) for i in range(6)])
    iio.imwrite(tmp_path / "v.mp4", frames, fps=6, macro_block_size=1, quality=9)
    Image.fromarray(np.full((32, 48), 255, np.uint8)).save(tmp_path / "mask.png")
    s = Run(_cfg(tmp_path / "v.mp4", tmp_path / "out", tmp_path / "mask.png", stride=2), net=StandInNet())()
    assert s["ok"] == 3 and {Path(p).name for p in s["keypoint_files"].values()} == RUN_FILES
    labels = sio.load_slp(str(tmp_path / "out" / "keypoints.slp"), open_videos=False)
    assert labels.videos[0].filename == str((tmp_path / "v.mp4").resolve())
    assert [lf.frame_idx for lf in labels] == [0, 2, 4]
    np.testing.assert_array_equal(loadmat(tmp_path / "out" / "keypoints_dannce.mat")["sampleID"].ravel(), [0, 2, 4])
