"""moremouse-app without a browser: uploads, settings, mask preview, the reporting run, what an output
folder offers (meshes, embedding colours, keypoint files and trajectories) and the callbacks that wire
them to the page (issue #23). The browser test is tests/test_app_browser.py."""

from __future__ import annotations

import json
import threading
import zipfile
from pathlib import Path

import numpy as np
import pytest
import torch
from PIL import Image

from moremouse.app import adapter as A
from moremouse.app.callbacks import RELEASED, AppCallbacks
from moremouse.errors import ConfigError, InputError

pytestmark = pytest.mark.usefixtures("one_thread")

SMALL = ["mesh.resolution=64", "views.resolution=96"]


def blob(h=192, w=256, alpha=False):
    """A dark elliptic 'mouse' on a light floor (H,W,3) uint8; with ``alpha`` its mask as alpha."""
    yy, xx = np.mgrid[:h, :w]
    m = ((xx - w * 0.5) / (w * 0.27)) ** 2 + ((yy - h * 0.55) / (h * 0.18)) ** 2 < 1
    rgb = np.full((h, w, 3), 232, np.uint8)
    rgb[m] = (38, 34, 34)
    if alpha:
        return np.dstack([rgb, (m * 255).astype(np.uint8)]), m
    return rgb, m


def save(path: Path, arr) -> Path:
    Image.fromarray(arr).save(path)
    return path


@pytest.fixture(scope="module")
def base():
    return A.default_settings(SMALL)


@pytest.fixture(scope="module")
def cache():
    return A.NetworkCache()


# -- uploads -----------------------------------------------------------------------------------------
def test_stage_one_image_many_images_video(tmp_path):
    a = save(tmp_path / "a b.png", blob()[0])
    b = save(tmp_path / "b.jpg", blob()[0])
    one = A.stage_upload([a], tmp_path / "s1")
    assert one.kind == "image" and one.path.name == "a_b.png" and one.path.is_file()
    many = A.stage_upload([b, a], tmp_path / "s2")
    assert many.kind == "folder" and sorted(p.name for p in many.path.iterdir()) == ["a_b.png", "b.jpg"]
    vid = tmp_path / "session.mp4"
    vid.write_bytes(b"\0" * 16)
    v = A.stage_upload([str(vid)], tmp_path / "s3")
    assert v.kind == "video" and v.path.read_bytes() == vid.read_bytes()


def test_stage_zip_keeps_only_images_inside_the_folder(tmp_path):
    z = tmp_path / "frames.zip"
    png = tmp_path / "f.png"
    save(png, blob()[0])
    with zipfile.ZipFile(z, "w") as zf:
        zf.write(png, "day1/f000.png")
        zf.write(png, "day1/sub/f001.png")
        zf.writestr(zipfile.ZipInfo("../../escape.png"), png.read_bytes())  # points outside: left out
        zf.writestr(zipfile.ZipInfo("/abs/root.png"), png.read_bytes())  # absolute: kept inside, flattened
        zf.write(png, "__MACOSX/day1/._f000.png")
        zf.write(png, ".hidden.png")
        zf.writestr("notes.txt", "not a frame")
    s = A.stage_upload([z], tmp_path / "s")
    assert s.kind == "folder"
    assert sorted(p.name for p in s.path.iterdir()) == ["abs_root.png", "day1_f000.png", "day1_sub_f001.png"]
    assert sorted(s.names) == sorted(p.name for p in s.path.iterdir())
    assert not list(tmp_path.rglob("escape.png")) and not Path("/abs/root.png").exists()


@pytest.mark.parametrize("case, needle", [
    ("nothing", "upload a photo"), ("txt", "not an image"), ("mix", "not a mix"), ("badzip", "zip archive"),
    ("emptyzip", "holds no images"),
])
def test_stage_refuses_in_one_line(tmp_path, case, needle):
    png = save(tmp_path / "a.png", blob()[0])
    files = {"nothing": [], "txt": [tmp_path / "x.txt"], "mix": [png, tmp_path / "v.mp4"],
             "badzip": [tmp_path / "bad.zip"], "emptyzip": [tmp_path / "empty.zip"]}[case]
    (tmp_path / "x.txt").write_text("hello")
    (tmp_path / "v.mp4").write_bytes(b"\0")
    (tmp_path / "bad.zip").write_bytes(b"PK\3\4 this is not a zip")
    with zipfile.ZipFile(tmp_path / "empty.zip", "w") as zf:
        zf.writestr("readme.md", "no frames")
    with pytest.raises(InputError) as e:
        A.stage_upload(files, tmp_path / "s")
    assert needle in str(e.value) and "\n" not in str(e.value)


# -- settings ----------------------------------------------------------------------------------------
def test_default_settings_are_the_reconstruct_yaml_with_overrides():
    d = A.default_settings(["mesh.resolution=64", "turntable=true"])
    assert d["mesh"]["resolution"] == 64 and d["turntable"] is True and d["views"]["resolution"] == 256
    assert "hydra" not in d and "defaults" not in d
    for bad, needle in (["nonsense.key=1"], "unknown"), (["mesh.resolution=-3"], "mesh.resolution"), \
                       (["mesh.resolution"], "KEY=VALUE"):
        with pytest.raises(ConfigError) as e:
            A.default_settings(bad)
        assert needle in str(e.value), str(e.value)


def test_build_config_mask_choices(tmp_path, base):
    img = save(tmp_path / "p.png", blob()[0])
    cfg = A.build_config(base, input=img, mask="box", box="200, 40, 30, 150", settings={"mesh.resolution": 48})
    assert cfg.mask == "grabcut" and cfg.segmenter.options["box"] == [30, 40, 200, 150]
    assert cfg.mesh.resolution == 48 and cfg.ckpt_path == A.released_weights() and cfg.progress is False
    assert A.build_config(base, input=img).mask is None
    assert A.build_config(base, input=img, mask="mog2").mask == "mog2"
    assert A.build_config(base, input=img, mask="file", mask_file=str(img)).mask == str(img)
    assert "box" not in A.build_config(base, input=img, mask="grabcut").segmenter.options
    for kw, needle in (dict(mask="box", box=""), "draw a box"), (dict(mask="box", box="1,2,3"), "four"), \
                      (dict(mask="box", box="5,5,6,90"), "empty"), (dict(mask="file"), "upload a mask"), \
                      (dict(mask="snake"), "unknown mask"), (dict(calibration="c.json"), "camera's name"), \
                      (dict(settings={"mesh.resolution": 0}), "mesh.resolution"):
        with pytest.raises(ConfigError) as e:
            A.build_config(base, input=img, **kw)
        assert needle in str(e.value), str(e.value)


def test_settings_key_changes_with_outputs_not_with_device(tmp_path, base):
    img = save(tmp_path / "p.png", blob()[0])
    k = A.settings_key(A.build_config(base, input=img))
    assert k == A.settings_key(A.build_config(base, input=img, settings={"stride": 3}))
    assert k != A.settings_key(A.build_config(base, input=img, settings={"mesh.resolution": 80}))
    assert k != A.settings_key(A.build_config(base, input=img, mask="mog2"))


def test_calibration_views(tmp_path):
    from moremouse.cameras import Cameras

    K = torch.tensor([[[900.0, 0, 320], [0, 900.0, 240], [0, 0, 1]]]).repeat(2, 1, 1)
    Cameras(K, torch.eye(3).repeat(2, 1, 1), torch.zeros(2, 3), 640, 480, None, ["top", "side"]).save(
        str(tmp_path / "cameras.json"))
    assert A.calibration_views(str(tmp_path / "cameras.json")) == ["top", "side"]
    (tmp_path / "bad.json").write_text("{not json")
    with pytest.raises(InputError, match="not a cameras.json"):
        A.calibration_views(str(tmp_path / "bad.json"))


@pytest.mark.assets
def test_calibration_views_of_the_real_rig(assets_root):
    path = assets_root / "real" / "markerless_mouse_1" / "cameras.json"
    if not path.is_file():
        pytest.skip(f"{path} not available")
    names = A.calibration_views(str(path))
    assert len(names) == 6


# -- mask preview --------------------------------------------------------------------------------------
def test_overlay_tints_the_mask_and_draws_the_box():
    rgb, m = blob()
    out = A.overlay(rgb, m.astype(np.float32), [10, 10, 60, 50])
    assert out.shape == rgb.shape and out.dtype == np.uint8
    assert (out[~m][:, 0] >= rgb[~m][:, 0]).all()
    assert out[m].astype(int)[:, 0].mean() > rgb[m].astype(int)[:, 0].mean() + 50  # tinted red
    assert tuple(out[10, 30]) == (255, 220, 0) and tuple(out[30, 60]) == (255, 220, 0)
    assert tuple(out[100, 5]) == tuple(rgb[100, 5])


def test_preview_is_the_runs_mask(tmp_path, base):
    rgba, m = blob(alpha=True)
    img = save(tmp_path / "a.png", rgba)
    p = A.preview_mask(A.build_config(base, input=img))
    assert p.error is None and p.source == "alpha channel" and ((p.mask > 0.5) == m).all()
    rgb, m = blob()
    img = save(tmp_path / "b.png", rgb)
    p = A.preview_mask(A.build_config(base, input=img, mask="box", box="40,60,220,170"))
    assert p.error is None and p.source == "segmenter grabcut"
    fg = p.mask > 0.5
    assert fg[:60].sum() == 0 and fg[:, :40].sum() == 0 and (fg & m).sum() / (fg | m).sum() > 0.8


def test_preview_of_a_corrupt_image_is_one_error_line(tmp_path, base):
    bad = tmp_path / "broken.png"
    bad.write_bytes(b"\x89PNG\r\n\x1a\n" + b"garbage" * 20)
    p = A.preview_mask(A.build_config(base, input=bad))
    assert p.mask is None and p.error.startswith("InputError: cannot read image") and "\n" not in p.error
    frames = tmp_path / "frames"  # a folder: the first readable frame is shown, the unreadable one named
    frames.mkdir()
    bad.rename(frames / "a.png")
    save(frames / "b.png", blob(alpha=True)[0])
    p = A.preview_mask(A.build_config(base, input=frames))
    assert p.error is None and p.frame == "b" and p.unreadable[0].startswith("a: InputError: cannot read image")
    cb = AppCallbacks(tmp_path / "work", base)
    state, img, status = cb.upload([str(frames / "a.png"), str(frames / "b.png")], {}, *_ui_args())
    assert img is not None and "mask of b" in status and "1 unreadable frame before it will fail: a:" in status


# -- the run -------------------------------------------------------------------------------------------
@pytest.mark.slow  # three reconstructions, ~3 s
def test_reconstruct_reports_every_frame_and_a_failed_one_does_not_stop_the_rest(tmp_path, base, cache):
    frames = tmp_path / "frames"
    frames.mkdir()
    save(frames / "a.png", blob()[0])
    (frames / "b.png").write_bytes(b"not a png at all")
    save(frames / "c.png", blob(alpha=True)[0])
    cfg = A.build_config(base, input=frames, out=tmp_path / "out")
    seen = []
    summary = A.reconstruct(cfg, cache.get(cfg.ckpt_path, "cpu"),
                            on_frame=lambda r, i, n: seen.append((r["name"], r["status"], i, n)))
    assert [s[:2] for s in seen] == [("a", "ok"), ("b", "failed"), ("c", "ok")] and seen[-1][2:] == (3, 3)
    assert summary["ok"] == 2 and summary["failed"] == 1 and summary["exit_code"] == 0
    assert summary["failed_frames"][0]["reason"].startswith("InputError: cannot read image")
    f = A.frame_files(tmp_path / "out", "a")
    assert f.glb and f.sheet and f.record["status"] == "ok"
    assert [p.name for p in f.downloads][:3] == ["mesh.glb", "mesh.obj", "mesh.ply"]
    # every keypoint file the run wrote is offered (none when the reconstruction writes none)
    run = [p.name for p in A.run_files(tmp_path / "out")]
    assert run[:2] == ["frames.json", "run.json"]
    assert sorted(run[2:]) == sorted(p.name for p in (tmp_path / "out").glob("keypoints*") if p.is_file())
    assert {p.name for p in f.downloads} >= {p.name for p in f.folder.glob("keypoints*")}
    assert (f.keypoints_png is None) == (not (f.folder / "keypoints.png").is_file())


def test_stop_between_frames_keeps_the_finished_ones_and_resumes(tmp_path, base, cache):
    frames = tmp_path / "frames"
    frames.mkdir()
    for n in ("a", "b"):
        save(frames / f"{n}.png", blob(alpha=True)[0])
    cfg = A.build_config(base, input=frames, out=tmp_path / "out")
    net = cache.get(cfg.ckpt_path, "cpu")
    stop = threading.Event()
    s = A.reconstruct(cfg, net, on_frame=lambda r, i, n: stop.set(), stop=stop)
    assert s["stopped"] and s["ok"] == 1 and s["total"] == 1
    assert not (tmp_path / "out" / "b").exists()
    s = A.reconstruct(A.build_config(base, input=frames, out=tmp_path / "out"), net)  # the lock was released
    assert (s["skipped"], s["ok"]) == (1, 1)


def test_embedding_glb_colours_are_the_embedding(tmp_path, base, cache):
    import trimesh

    img = save(tmp_path / "m.png", blob(alpha=True)[0])
    cfg = A.build_config(base, input=img, out=tmp_path / "out")
    assert A.reconstruct(cfg, cache.get(cfg.ckpt_path, "cpu"))["ok"] == 1
    glb = tmp_path / "out" / "m" / "mesh.glb"
    dest = A.embedding_glb(glb, tmp_path / "view" / "m_embedding.glb")
    src = trimesh.load(glb, process=False)
    got = trimesh.load(dest, process=False)
    g0, g1 = list(src.geometry.values())[0], list(got.geometry.values())[0]
    emb = np.asarray(g0.vertex_attributes["_EMBEDDING"])[:, :3]
    assert np.abs(g1.visual.vertex_colors[:, :3] / 255.0 - np.clip(emb, 0, 1)).max() < 1 / 255 + 1e-6
    assert np.allclose(g1.vertices, g0.vertices)
    assert np.allclose(src.graph[src.graph.nodes_geometry[0]][0], got.graph[got.graph.nodes_geometry[0]][0])
    assert not np.allclose(g1.visual.vertex_colors, g0.visual.vertex_colors)


# -- keypoint files ------------------------------------------------------------------------------------
RUN_HEADER = "frame,index,name,x,y,z,u,v,visible,units"


def _run_csv(path: Path, frames=("frame_000000", "frame_000002"), names=("nose", "neck", "tail_root")):
    lines = [RUN_HEADER]
    for i, f in enumerate(frames):
        for k, n in enumerate(names):
            lines.append(f"{f},{2 * i},{n},{i + k},{10 * i},{-k},{100 + i},{50 + k},1,mm")
    lines.append(f"{frames[-1]},2,paw,,,,,,,mm")  # a keypoint not estimated: NaN
    path.write_text("\n".join(lines) + "\n")
    return path


def test_read_keypoints_csv_run_frame_and_wide_layouts(tmp_path):
    t = A.read_keypoints_csv(_run_csv(tmp_path / "keypoints.csv"))
    assert t["frames"] == ["frame_000000", "frame_000002"] and t["axes"] == list("xyzuv") and t["units"] == "mm"
    assert t["tracks"]["neck"].tolist() == [[1, 0, -1, 100, 51], [2, 10, -1, 101, 51]]
    assert np.isnan(t["tracks"]["paw"]).all()
    (tmp_path / "frame.csv").write_text("name,x,y,z,u,v,visible,units\nnose,1,2,3,4,5,1,scene units (1 = 180 mm)\n")
    f = A.read_keypoints_csv(tmp_path / "frame.csv")
    assert f["frames"] == ["0"] and f["tracks"]["nose"].tolist() == [[1, 2, 3, 4, 5]]
    (tmp_path / "wide.csv").write_text("frame,nose_x,nose_y,nose_z\n0,1,2,3\n1,4,5,6\n")
    w = A.read_keypoints_csv(tmp_path / "wide.csv")
    assert w["axes"] == ["x", "y", "z"] and w["tracks"]["nose"].tolist() == [[1, 2, 3], [4, 5, 6]]
    (tmp_path / "junk.csv").write_text("a,b\n1,2\n")
    with pytest.raises(InputError, match="no keypoint columns"):
        A.read_keypoints_csv(tmp_path / "junk.csv")


def test_keypoint_files_and_tracks_of_a_folder(tmp_path):
    out = tmp_path / "out"
    for i, name in enumerate(("f0", "f1", "f2")):
        (out / name).mkdir(parents=True)
        (out / name / "mesh.glb").write_bytes(b"glb")
        (out / name / "keypoints.csv").write_text(f"name,x,y,z,u,v,visible,units\nnose,{i},0,0,1,1,1,mm\n"
                                                  f"neck,{2 * i},0,0,1,1,1,mm\n")
        save(out / name / "keypoints.png", blob()[0])
    f = A.frame_files(out, "f1")
    assert f.keypoints_png.name == "keypoints.png"
    assert [p.name for p in f.downloads] == ["mesh.glb", "keypoints.csv", "keypoints.png"]
    per = A.keypoint_tracks(out, ["f0", "f2", "f1"])
    assert per["frames"] == ["f0", "f2", "f1"] and per["tracks"]["neck"][:, 0].tolist() == [0, 4, 2]
    _run_csv(out / "keypoints.csv")
    _run_csv(out / "keypoints_smoothed.csv", names=("nose",))
    (out / "keypoints_dannce.mat").write_bytes(b"MATLAB")
    (out / "keypoints.slp").write_bytes(b"slp")
    (out / "frames.json").write_text("{}")
    assert [p.name for p in A.run_files(out)] == ["frames.json", "keypoints.csv", "keypoints_smoothed.csv",
                                                 "keypoints_dannce.mat", "keypoints.slp"]
    run = A.keypoint_tracks(out, ["f0"])
    assert run["file"] == "keypoints.csv" and run["frames"] == ["frame_000000", "frame_000002"]
    assert list(A.keypoint_tracks(out, [], smoothed=True)["tracks"]) == ["nose", "paw"]
    pytest.importorskip("pandas")
    table, names, picked, note = AppCallbacks.trajectories(run, "z", None)
    assert picked == ["nose", "neck", "tail_root"] and "mm" in note
    assert table["value"].tolist() == [0, 0, -1, -1, -2, -2] and table["keypoint"].tolist()[::2] == picked
    assert AppCallbacks.trajectories(None, "x", None)[0] is None


def test_keypoint_files_written_by_the_reconstruct_library_are_read(tmp_path):
    """When moremouse.reconstruct writes keypoint files, the app reads what it wrote."""
    ko = pytest.importorskip("moremouse.reconstruct.keypoint_outputs")
    from moremouse.body.keypoints import MOUSE22_NAMES

    rng = np.random.default_rng(0)
    frames = []
    for i in range(3):
        scene = rng.normal(size=(22, 3))
        frames.append((f"frame_{i:06d}", {"names": list(MOUSE22_NAMES), "scene": scene, "camera_frame": scene,
                                          "image_px": rng.uniform(0, 100, (22, 2)), "visible": None}))
    ko.write_run_keypoints(tmp_path, frames, source=None, indices=[0, 1, 2], smooth=False)
    t = A.keypoint_tracks(tmp_path, [])
    assert t["frames"] == [f for f, _ in frames] and list(t["tracks"]) == list(MOUSE22_NAMES)
    assert np.allclose(t["tracks"]["nose"][:, :3], np.stack([kp["scene"][2] for _, kp in frames]), atol=1e-4)


# -- callbacks -----------------------------------------------------------------------------------------
def _ui_args(mask="auto", box="", mask_file=None, settings=(64, 96, False, 1, 0, "cpu")):
    return [RELEASED, mask, box, mask_file, None, None, list(settings)]


def test_callbacks_upload_preview_click_run_and_show(tmp_path, base, cache):
    cb = AppCallbacks(tmp_path / "work", base, cache=cache)
    assert cb.defaults()["mesh.resolution"] == 64 and cb.checkpoints == [RELEASED]
    rgb, m = blob()
    photo = save(tmp_path / "mouse.png", rgb)
    state, img, status = cb.upload([str(photo)], {}, *_ui_args())
    assert img.shape == rgb.shape and "Press Reconstruct" in status and "grabcut" in status
    assert Path(state["input"]).parent.parent.parent == cb.work
    state, box, mask = cb.click(state, 230, 175, "")
    assert box == "" and mask == "box" and state["corner"] == [230, 175]
    state, box, mask = cb.click(state, 30, 60, box)
    assert box == "30, 60, 230, 175" and "corner" not in state
    img, status = cb.preview(state, *_ui_args("box", box))
    assert tuple(img[60, 100]) == (255, 220, 0) and "covers" in status
    updates = list(cb.run(state, *_ui_args("box", box)))
    assert updates[0].progress == (0, None) and not updates[0].finished
    assert updates[1].progress == (1, 1) and updates[1].frame.model.endswith("mesh.glb")
    last = updates[-1]
    assert last.finished and last.status.startswith("Done: 1 reconstructed") and last.table[0][:2] == ["mouse", "ok"]
    out = Path(state["out"])
    assert {Path(p).name for p in last.run_downloads} >= {"frames.json", "run.json"} | \
        {p.name for p in out.glob("keypoints*")}
    assert any(p.endswith(".zip") for p in last.run_downloads)
    if (out / "keypoints.csv").is_file():  # the trajectories come from the run's keypoints.csv
        assert last.tracks["frames"] == ["mouse"] and len(last.tracks["tracks"]) == 22
        assert cb.frame_view(state, 0, "RGB").keypoints.endswith("keypoints.png")
    else:
        assert last.tracks is None
    with zipfile.ZipFile(next(p for p in last.run_downloads if p.endswith(".zip"))) as zf:
        assert "mouse/mesh.glb" in zf.namelist() and not any(n.startswith(".") for n in zf.namelist())
    fv = cb.frame_view(state, 0, "embedding")
    assert fv.model.endswith("mouse_embedding.glb") and Path(fv.model).is_file() and "dmtet" in fv.info
    assert Path(fv.sheet).name == "views.png" and Path(fv.downloads[0]).name == "mesh.glb"
    assert json.loads((Path(state["out"]) / "frames.json").read_text())["frames"][0]["status"] == "ok"
    again = list(cb.run(state, *_ui_args("box", box)))  # same settings: the same folder, resumed
    assert again[-1].status.startswith("Done: 0 reconstructed, 1 already complete")


def test_callbacks_errors_are_one_line_and_the_app_goes_on(tmp_path, base, cache):
    cb = AppCallbacks(tmp_path / "work", base, cache=cache)
    bad = tmp_path / "corrupt.png"
    bad.write_bytes(b"\x89PNG\r\n\x1a\n" + b"\0" * 64)
    state, img, status = cb.upload([str(bad)], {}, *_ui_args())
    assert status.startswith("**Error:** InputError: cannot read image") and "\n" not in status
    ups = list(cb.run(state, *_ui_args()))
    assert ups[-1].finished and ups[-1].status.startswith("**Error:** Done: 0 reconstructed")
    assert "failed **corrupt**: InputError: cannot read image" in ups[-1].status and ups[-1].frame is None
    _, _, status = cb.upload([str(tmp_path / "notes.txt")], {}, *_ui_args())
    assert status.startswith("**Error:** InputError") and "not an image" in status
    ups = list(cb.run({}, *_ui_args()))
    assert ups[-1].status.startswith("**Error:** InputError: upload a photo")
    good = save(tmp_path / "ok.png", blob(alpha=True)[0])
    state, _, _ = cb.upload([str(good)], {}, *_ui_args())
    ups = list(cb.run(state, *_ui_args(settings=(64, 96, False, 1, 0, "cuda:99"))))
    assert ups[-1].status.startswith("**Error:** ConfigError: device=cuda:99")
    ups = list(cb.run(state, *_ui_args(settings=("x", 96, False, 1, 0, "cpu"))))
    assert "whole number" in ups[-1].status
    ups = list(cb.run(state, "/nonexistent/w.ckpt", "auto", "", None, None, None, [64, 96, False, 1, 0, "cpu"]))
    assert ups[-1].status.startswith("**Error:**") and "not found" in ups[-1].status
    ups = list(cb.run(state, *_ui_args()))  # and a good run still works afterwards
    assert ups[-1].status.startswith("Done: 1 reconstructed")
    names, first, msg = cb.calibration(str(bad))
    assert names == [] and msg.startswith("**Error:**")


# -- the command line ----------------------------------------------------------------------------------
def test_cli_refuses_bad_options_in_one_line(tmp_path, capsys):
    import socket

    from moremouse.app import cli

    for argv, needle in ((["--set", "mesh.resolution=0"], "mesh.resolution"), (["--port", "70000"], "0..65535"),
                         (["--ckpt", str(tmp_path / "none.ckpt")], "no such file")):
        with pytest.raises(SystemExit) as e:
            cli.main(argv + ["--out", str(tmp_path / "w")])
        assert e.value.code == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert err[-1].startswith("error:") and needle in err[-1], err
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen(1)
        with pytest.raises(ConfigError, match="choose another --port"):
            cli.prepare(cli.parser().parse_args(["--port", str(s.getsockname()[1]), "--out", str(tmp_path / "w")]))
    cb, host, port = cli.prepare(cli.parser().parse_args(["--port", "0", "--out", str(tmp_path / "w")] +
                                                         sum((["--set", o] for o in SMALL), [])))
    assert host == "127.0.0.1" and 0 < port < 65536 and cb.base["mesh"]["resolution"] == 64


def test_the_page_builds_with_its_element_ids(tmp_path, base):
    pytest.importorskip("gradio")
    from moremouse.app import ui

    demo = ui.build(AppCallbacks(tmp_path / "work", base))
    ids = {b.elem_id for b in demo.blocks.values() if getattr(b, "elem_id", None)}
    assert {"input-files", "mask-choice", "box", "preview", "run-btn", "status", "viewer", "colour", "frame-slider",
            "downloads", "run-downloads", "sheet", "frames-table", "trajectories"} <= ids


@pytest.mark.slow  # a 4-frame video through the whole run, ~6 s
def test_callbacks_video_frames_slider_and_trajectories(tmp_path, base, cache):
    """A video: every frame reconstructed (median background masks), the frame views move with the
    slider, and the run's keypoint trajectories have one row per frame when it wrote keypoints.csv."""
    import imageio.v3 as iio

    frames = []
    for i in range(4):  # a dark blob walking across a fixed light floor
        rgb = np.full((96, 128, 3), 228, np.uint8)
        yy, xx = np.mgrid[:96, :128]
        rgb[((xx - 40 - 14 * i) / 22.0) ** 2 + ((yy - 55) / 11.0) ** 2 < 1] = (36, 32, 32)
        frames.append(rgb)
    video = tmp_path / "walk.mp4"
    iio.imwrite(video, np.stack(frames), fps=5, codec="libx264", macro_block_size=16)
    cb = AppCallbacks(tmp_path / "work", base, cache=cache)
    state, img, status = cb.upload([str(video)], {}, *_ui_args())
    assert state["kind"] == "video" and "median_background" in status, status
    ups = list(cb.run(state, *_ui_args()))
    last = ups[-1]
    assert last.status.startswith("Done: 4 reconstructed"), last.status
    assert last.frames == [f"frame_{i:06d}" for i in range(4)]
    assert [u.progress[0] for u in ups[1:5]] == [1, 2, 3, 4]  # the total: the container's frame count, if it has one
    assert {u.progress[1] for u in ups[1:5]} <= {4, None}
    views = [cb.frame_view(state, i, "RGB") for i in range(4)]
    assert [v.name for v in views] == last.frames and len({v.model for v in views}) == 4
    assert cb.frame_view(state, 99, "RGB").name == "frame_000003"  # clipped to the last frame
    if (Path(state["out"]) / "keypoints.csv").is_file():
        assert last.tracks["frames"] == last.frames and all(len(v) == 4 for v in last.tracks["tracks"].values())
        table, names, picked, note = cb.trajectories(last.tracks, "u", None)
        assert len(table) == 4 * len(picked) and "pixels" in note
