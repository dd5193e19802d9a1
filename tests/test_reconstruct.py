"""moremouse-reconstruct end to end with a random-init tiny checkpoint whose field is set by hand to an
analytic ellipsoid (density) with position-coded colours, so meshes, colours and embeddings can be
checked against closed forms: single image, folder with bad frames, video, resume, refusal of a
foreign ``out``, exports, sheet, frames.json, camera conventions, the CLI, the real frame-0 views."""

import json
import math
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
import trimesh
from omegaconf import OmegaConf
from PIL import Image

import moremouse.configs
from moremouse.errors import ConfigError, RunDirError
from moremouse.models import MoReMouseNet
from moremouse.reconstruct.camera import CameraConfig, input_camera, source_intrinsics
from moremouse.reconstruct.config import ReconstructConfig
from moremouse.reconstruct.mesh import MeshConfig, extract_mesh, model_to_scene, scene_to_model
from moremouse.reconstruct.pipeline import TIMING_KEYS
from moremouse.reconstruct.runner import run_reconstruction

pytestmark = pytest.mark.usefixtures("one_thread")
TINY = Path(moremouse.configs.__file__).parent / "model" / "tiny.yaml"
SEMI = (0.2, 0.45, 0.25)  # ellipsoid semi-axes (scene units) at the default level 10
S, C = 2.0, 3.0  # position gain of the trunk, colour gain of the features head
FAST = {"mesh": {"resolution": 40, "coarse": 16}, "views": {"resolution": 48, "turntable_frames": 4,
                                                           "turntable_resolution": 32}}


DMTET = {"name": "dmtet", "radius": 0.87, "grid_resolution": 16, "export_resolution": 24, "grid_bound": 0.6,
         "sdf_source": "density", "sdf_bias": -3.0}


def tiny_model_cfg():
    """model=tiny with one shared trunk (``field.color_channels: 0``): the hand-set field below
    routes the position through the shared trunk into every head."""
    cfg = OmegaConf.load(TINY)
    cfg.field.color_channels = 0
    return cfg


def ellipsoid_net(semi=SEMI, frame="world", level=10.0, A=6.0, renderer=None):
    """The tiny model (random init) with its field replaced by: σ = exp(A - 1 - Σ w_k g(S p_k)),
    g(x) = x tanh(x/2), p = point / radius (so σ = ``level`` on the ellipsoid ``semi``); RGB_k =
    sigmoid(C S p_k), embedding_k = sigmoid(-C S p_(k+1 mod 3)). Every other input is ignored."""
    torch.manual_seed(0)
    over = {"frame": frame} if renderer is None else {"frame": frame, "renderer": renderer}
    net = MoReMouseNet.from_config(tiny_model_cfg(), **over).eval()
    fld, g = net.field, (lambda x: x * math.tanh(x / 2))
    w = [(A - 1 - math.log(level)) / g(S * a / fld.radius) for a in semi]
    lin = [m for m in fld.trunk if isinstance(m, torch.nn.Linear)]
    n_in = lin[0].in_features  # the last 3 inputs are the point position / radius
    with torch.no_grad():
        for m in fld.modules():
            if isinstance(m, torch.nn.Linear):
                m.weight.zero_()
                m.bias.zero_()
        for k in range(3):  # silu(±S p_k): their sum is even in p_k, their difference is S p_k
            lin[0].weight[k, n_in - 3 + k], lin[0].weight[3 + k, n_in - 3 + k] = S, -S
        for i, layer in enumerate(lin[1:]):  # pass through in SiLU's linear regime (offset +10)
            layer.weight[range(6), range(6)] = 1.0
            if i == 0:
                layer.bias[:6] = 10.0
        d0, d1 = fld.heads["density"][0], fld.heads["density"][2]
        for k in range(3):
            d0.weight[0, k] = d0.weight[0, 3 + k] = w[k]
        d0.bias[0], d1.weight[0, 0], d1.bias[0] = -20 * sum(w) + 10, -1.0, A + 10
        f0, f1 = fld.heads["features"][0], fld.heads["features"][2]
        for k in range(3):
            f0.weight[k, k], f0.weight[k, 3 + k], f0.bias[k] = 1.0, -1.0, 10.0
            f1.weight[k, k], f1.bias[k] = C, -10 * C
            f1.weight[3 + k, (k + 1) % 3], f1.bias[3 + k] = -C, 10 * C
    return net


def analytic_features(points, radius=0.87):
    p = np.asarray(points, np.float64) / radius
    sig = lambda x: 1 / (1 + np.exp(-x))  # noqa: E731
    return sig(C * S * p), sig(-C * S * np.roll(p, -1, axis=1))


def save_ckpt(net, path, **model_over):
    path.parent.mkdir(parents=True, exist_ok=True)
    model = {**OmegaConf.to_container(tiny_model_cfg()), **model_over}
    torch.save({"hyper_parameters": {"model": model},
                "state_dict": {f"net.{k}": v for k, v in net.state_dict().items()}}, path)
    return path


@pytest.fixture(scope="module")
def ckpt(tmp_path_factory):
    return save_ckpt(ellipsoid_net(), tmp_path_factory.mktemp("run") / "checkpoints" / "last.ckpt")


def blob_image(h=90, w=120, cx=60, cy=45, rx=30, ry=18, floor=225):
    yy, xx = np.mgrid[:h, :w]
    img = np.full((h, w, 3), floor, np.uint8)
    blob = ((xx - cx) / rx) ** 2 + ((yy - cy) / ry) ** 2 < 1
    img[blob] = (40, 34, 30)
    return img, blob


def config(ckpt, inp, out, **over):
    d = {"ckpt_path": str(ckpt), "input": str(inp), "out": str(out), "progress": False, **FAST}
    for k, v in over.items():
        if isinstance(v, dict) and isinstance(d.get(k), dict):
            d[k] = {**d[k], **v}
        else:
            d[k] = v
    return ReconstructConfig.from_any(d)


@pytest.fixture(scope="module")
def single(ckpt, tmp_path_factory):
    tmp = tmp_path_factory.mktemp("single")
    Image.fromarray(blob_image()[0]).save(tmp / "mouse.png")
    summary = run_reconstruction(config(ckpt, tmp / "mouse.png", tmp / "out", turntable=True))
    return tmp / "out", summary


# -- one image ----------------------------------------------------------------------------------------
def test_single_image_outputs_and_frames_json(single):
    out, summary = single
    assert summary["ok"] == 1 and summary["failed"] == 0 and summary["exit_code"] == 0
    folder = out / "mouse"
    rec = json.loads((folder / "frame.json").read_text())
    expected = {"mesh.obj", "mesh.ply", "mesh.glb", "views.png", "input.png", "input_mask.png", "mask.png",
                "turntable.gif", "turntable.mp4", "keypoints.csv", "keypoints.png"}
    assert set(rec["outputs"]) == expected and all((folder / f).is_file() for f in expected)
    assert rec["mask_source"] == "segmenter grabcut" and rec["mesh"]["method"] == "marching_cubes"
    # the input camera's orientation comes from the pose estimator (camera.viewpoint: estimate)
    assert rec["camera"]["viewpoint"] == "estimate" and 0 <= rec["camera"]["pose_confidence"] <= 1
    assert len(rec["keypoints"]["names"]) == 22 and rec["keypoints"]["units"].startswith("scene units")
    lo, hi = np.array(rec["mesh"]["bounds"])
    assert np.allclose(hi, SEMI, atol=0.03) and np.allclose(lo, -np.array(SEMI), atol=0.03)
    frames = json.loads((out / "frames.json").read_text())
    (fr,) = frames["frames"]
    assert fr["status"] == "ok" and fr["reason"] is None and set(fr["timings"]) == set(TIMING_KEYS)
    t = fr["timings"]
    stages = ("preprocess", "pose", "encode", "mesh", "renders", "export")
    assert t["total"] == pytest.approx(sum(t[k] for k in stages), abs=1e-3)
    assert frames["summary"]["ok"] == 1 and not list(out.glob(".*partial*"))
    run = json.loads((out / "run.json").read_text())
    assert run["settings"]["mask"] == {"mode": "auto", "segmenter": "grabcut", "options": {}}
    assert Image.open(folder / "input.png").size == (64, 64)  # the tiny encoder's input size


def test_sheet_and_turntable(single):
    out, _ = single
    r, pad = FAST["views"]["resolution"], 2
    sheet = np.asarray(Image.open(out / "mouse" / "views.png"))
    assert sheet.shape == (3 * (r + pad) + pad, 4 * (r + pad) + pad, 3)
    gif = Image.open(out / "mouse" / "turntable.gif")
    assert gif.n_frames == 4 and gif.size == (32, 32)
    import imageio.v3 as iio

    assert len(list(iio.imiter(out / "mouse" / "turntable.mp4"))) == 4


def test_exports_round_trip_with_colours_and_embedding(single):
    folder = single[0] / "mouse"
    n = json.loads((folder / "frame.json").read_text())["mesh"]["vertices"]
    obj = trimesh.load(folder / "mesh.obj", process=False)
    rgb_true, emb_true = analytic_features(obj.vertices)
    assert len(obj.vertices) == n
    assert np.abs(obj.visual.vertex_colors[:, :3] / 255.0 - rgb_true).max() < 3 / 255
    ply = trimesh.load(folder / "mesh.ply", process=False)
    data = ply.metadata["_ply_raw"]["vertex"]["data"]
    assert len(ply.vertices) == n and np.array_equal(ply.visual.vertex_colors, obj.visual.vertex_colors)
    emb_ply = np.stack([data[f"embedding_{k}"] for k in range(3)], 1)
    assert np.abs(emb_ply - emb_true).max() < 3e-3
    scene = trimesh.load(folder / "mesh.glb", process=False)
    (glb,) = scene.geometry.values()
    assert len(glb.vertices) == n and np.allclose(glb.vertices, obj.vertices, atol=1e-6)
    assert np.abs(glb.vertex_attributes["_EMBEDDING"] - emb_ply).max() < 1e-6
    assert np.array_equal(glb.visual.vertex_colors, obj.visual.vertex_colors)
    # the glTF JSON itself: COLOR_0 and _EMBEDDING on the primitive, one entry per vertex
    raw = (folder / "mesh.glb").read_bytes()
    length = struct.unpack("<I", raw[12:16])[0]
    gltf = json.loads(raw[20:20 + length])
    attrs = gltf["meshes"][0]["primitives"][0]["attributes"]
    assert {"POSITION", "COLOR_0", "_EMBEDDING"} <= set(attrs)
    acc = gltf["accessors"][attrs["_EMBEDDING"]]
    assert acc["count"] == n and acc["type"] == "VEC3" and gltf["accessors"][attrs["COLOR_0"]]["count"] == n
    assert np.allclose(np.array(gltf["nodes"][0]["matrix"]).reshape(4, 4).T[:3, :3], [[1, 0, 0], [0, 0, 1], [0, -1, 0]])


# -- folders, failures, resume, refusal ----------------------------------------------------------------
def _folder(tmp):
    src, masks = tmp / "imgs", tmp / "masks"
    src.mkdir()
    masks.mkdir()
    img, blob = blob_image()
    for name in ("a", "c", "d"):
        Image.fromarray(img).save(src / f"{name}.png")
    (src / "b.png").write_bytes(b"\x89PNG broken")
    Image.fromarray((blob * 255).astype(np.uint8)).save(masks / "a.png")
    Image.fromarray((blob * 255).astype(np.uint8)).save(masks / "b.png")
    Image.fromarray(np.zeros(blob.shape, np.uint8)).save(masks / "c.png")
    Image.fromarray(np.full((10, 10), 255, np.uint8)).save(masks / "d.png")
    return src, masks


def test_folder_with_bad_frames_resume_and_refusal(ckpt, tmp_path):
    src, masks = _folder(tmp_path)
    out = tmp_path / "out"
    s1 = run_reconstruction(config(ckpt, src, out, mask=str(masks)))
    reasons = {f["name"]: f["reason"] for f in s1["failed_frames"]}
    assert s1["ok"] == 1 and set(reasons) == {"b", "c", "d"} and s1["exit_code"] == 0
    assert "cannot read image" in reasons["b"] and "empty mask" in reasons["c"] and "size mismatch" in reasons["d"]
    # nothing of the failed frames (.lock: the run's hold on the folder; keypoints*: the run's keypoint files)
    assert sorted(p.name for p in out.iterdir() if not p.name.startswith("keypoints")) == [
        ".lock", "a", "frames.json", "run.json"]
    frames = json.loads((out / "frames.json").read_text())["frames"]
    assert [f["status"] for f in frames] == ["ok", "failed", "failed", "failed"]
    # resume: a is skipped, the failed frames are tried again
    mtime = (out / "a" / "mesh.glb").stat().st_mtime_ns
    s2 = run_reconstruction(config(ckpt, src, out, mask=str(masks)))
    assert (s2["skipped"], s2["ok"], s2["failed"], s2["resumed"]) == (1, 0, 3, True)
    assert (out / "a" / "mesh.glb").stat().st_mtime_ns == mtime
    assert json.loads((out / "frames.json").read_text())["frames"][0]["status"] == "skipped"
    # other settings or another checkpoint: refused in one line, the folder untouched
    with pytest.raises(RunDirError, match="mesh.level"):
        run_reconstruction(config(ckpt, src, out, mask=str(masks), mesh={"level": 20.0}))
    other = save_ckpt(ellipsoid_net(semi=(0.3, 0.3, 0.3)), tmp_path / "other" / "last.ckpt")
    with pytest.raises(RunDirError, match="network"):
        run_reconstruction(config(other, src, out, mask=str(masks)))
    (tmp_path / "foreign").mkdir()
    (tmp_path / "foreign" / "x.txt").write_text("mine")
    with pytest.raises(RunDirError, match="not a moremouse-reconstruct folder"):
        run_reconstruction(config(ckpt, src, tmp_path / "foreign", mask=str(masks)))


def test_dmtet_checkpoint_exports_the_dmtet_mesh(tmp_path):
    # the DMTet surface is density head = -sdf_bias, i.e. σ = exp(3 - 1): build the ellipsoid at that level
    net = ellipsoid_net(level=math.exp(2.0), renderer=DMTET)
    ck = save_ckpt(net, tmp_path / "run" / "checkpoints" / "last.ckpt", renderer=DMTET)
    Image.fromarray(blob_image()[0]).save(tmp_path / "m.png")
    s = run_reconstruction(config(ck, tmp_path / "m.png", tmp_path / "out"))
    rec = json.loads((tmp_path / "out" / "m" / "frame.json").read_text())
    assert s["ok"] == 1 and rec["mesh"]["method"] == "dmtet" and rec["mesh"]["faces"] > 100
    lo, hi = np.array(rec["mesh"]["bounds"])
    assert np.allclose(hi, SEMI, atol=0.06) and np.allclose(lo, -np.array(SEMI), atol=0.06)  # a cell is 0.05
    obj = trimesh.load(tmp_path / "out" / "m" / "mesh.obj", process=False)
    assert np.abs(obj.visual.vertex_colors[:, :3] / 255.0 - analytic_features(obj.vertices)[0]).max() < 3 / 255


def test_every_frame_failing_gives_exit_code_1(ckpt, tmp_path):
    Image.fromarray(blob_image()[0]).save(tmp_path / "m.png")
    s = run_reconstruction(config(ckpt, tmp_path / "m.png", tmp_path / "out", mesh={"level": 1e6}))
    assert s["exit_code"] == 1 and "no surface at density level" in s["failed_frames"][0]["reason"]


def test_video_input_with_the_default_background_model(ckpt, tmp_path):
    import imageio.v3 as iio

    frames = [blob_image(h=64, w=160, cx=25 + 22 * i, cy=32, rx=16, ry=10)[0] for i in range(6)]
    iio.imwrite(tmp_path / "v.mp4", np.stack(frames), fps=6, macro_block_size=1, quality=9)
    s = run_reconstruction(config(ckpt, tmp_path / "v.mp4", tmp_path / "out", stride=2))
    assert s["ok"] == 3 and s["failed"] == 0
    recs = json.loads((tmp_path / "out" / "frames.json").read_text())["frames"]
    assert [r["name"] for r in recs] == ["frame_000000", "frame_000002", "frame_000004"]
    assert all(r["mask_source"] == "segmenter median_background" for r in recs)
    assert recs[1]["source"].endswith("v.mp4#2")


def test_rgba_alpha_is_the_mask(ckpt, tmp_path):
    img, blob = blob_image()
    Image.fromarray(np.dstack([img, (blob * 255).astype(np.uint8)])).save(tmp_path / "m.png")
    s = run_reconstruction(config(ckpt, tmp_path / "m.png", tmp_path / "out"))
    rec = json.loads((tmp_path / "out" / "m" / "frame.json").read_text())
    assert s["ok"] == 1 and rec["mask_source"] == "alpha channel"


# -- camera and frames ---------------------------------------------------------------------------------
def test_default_camera_on_the_dense_view_sphere():
    from moremouse.data.preprocess import preprocess_input

    cfg = CameraConfig(viewpoint="given")  # the configured sphere camera (the estimate: tests/test_pose.py)
    img, blob = blob_image()
    m = torch.from_numpy(blob.astype(np.float32))[..., None]
    _, _, A = preprocess_input(torch.from_numpy(img).float() / 255, m, fraction=0.75, out_size=(64, 64))
    from moremouse.data.preprocess import mask_centroid_extent

    centroid, extent = mask_centroid_extent(m[None])
    cam, info = input_camera(cfg, img.shape[:2], centroid[0], float(extent[0]), A, (64, 64))
    centre = cam.centers[0]
    assert float(centre.norm()) == pytest.approx(2.22, rel=1e-5)
    assert math.degrees(math.asin(float(centre[2]) / 2.22)) == pytest.approx(20.0, abs=1e-3)
    assert float(centre[1]) == pytest.approx(0.0, abs=1e-5) and float(centre[0]) > 0  # azimuth 0: +x
    uv, _ = cam.project(torch.zeros(1, 1, 3))  # the origin lands at the preprocessed image centre
    assert uv[0, 0].tolist() == pytest.approx([32.0, 32.0], abs=0.5)
    # focal: extent gives the training zoom, 0.75 * 64 * 2.22 / 0.8, whatever the photo
    assert cam.K[0, 0, 0].item() == pytest.approx(0.75 * 64 * 2.22 / 0.8, rel=1e-3)
    assert info["mode"] == "sphere" and len(info["K"]) == 3


def test_fov_focal_reproduces_the_render_intrinsics():
    from moremouse.cameras.rigs import intrinsics_from_fov

    K = source_intrinsics(CameraConfig(focal="fov"), (128, 128), torch.tensor([0.0, 0.0]), 1.0)
    assert torch.allclose(K, intrinsics_from_fov(29.86, 128, 128, 1))
    with pytest.raises(ConfigError, match="camera.focal"):
        CameraConfig(focal="guess")


def test_calibrated_camera_places_the_animal_on_the_floor_plane(tmp_path):
    from moremouse.cameras import Cameras
    from moremouse.cameras.rigs import look_at

    centre, subject = torch.tensor([[400.0, -300.0, 250.0]]), torch.tensor([30.0, 20.0, 30.0])
    R, t = look_at(centre, torch.tensor([0.0, 0.0, 30.0]))
    K = torch.tensor([[[900.0, 0, 320], [0, 900.0, 240], [0, 0, 1]]])
    Cameras(K, R, t, 640, 480, None, ["cam0"]).save(str(tmp_path / "cameras.json"))
    uv, _ = Cameras(K, R, t, 640, 480, None, ["cam0"]).project(subject[None, None])
    cfg = CameraConfig(calibration=str(tmp_path / "cameras.json"), view="cam0", subject_height_mm=30.0,
                       viewpoint="given")  # the rig's axes at a fixed height (the estimate: tests/test_pose.py)
    cam, info = input_camera(cfg, (240, 320), uv[0, 0] / 2, 50.0, torch.eye(3), (240, 320))  # a half-size photo
    assert info["subject_mm"] == pytest.approx(subject.tolist(), abs=1e-2)
    assert cam.K[0, 0, 0].item() == pytest.approx(450.0)  # K scaled to the photo
    uv2, _ = cam.project(torch.zeros(1, 1, 3))  # the subject is the scene origin
    assert uv2[0, 0].tolist() == pytest.approx((uv[0, 0] / 2).tolist(), abs=1e-2)
    with pytest.raises(ConfigError, match="camera.view"):
        input_camera(CameraConfig(calibration=str(tmp_path / "cameras.json"), view="nope", viewpoint="given"), (240, 320),
                     uv[0, 0], 50.0, torch.eye(3), (240, 320))


def test_input_view_models_export_in_the_scene_frame():
    from moremouse.cameras.rigs import look_at

    net = ellipsoid_net(frame="input_view")
    R, t = look_at(torch.tensor([[1.5, 1.0, 1.2]]))
    K = torch.tensor([[[100.0, 0, 32], [0, 100.0, 32], [0, 0, 1]]])
    with torch.no_grad():
        tri = net.encode(torch.ones(1, 64, 64, 3), K, t, R)
        mesh = extract_mesh(net, tri, R, MeshConfig(resolution=40, coarse=16))
    v = torch.from_numpy(mesh.verts)
    model = scene_to_model(v, "input_view", R)
    assert torch.allclose(model_to_scene(model, "input_view", R), v, atol=1e-5)
    # the field's ellipsoid is axis-aligned in the model frame, rotated by R^T in the scene frame
    assert np.allclose(model.abs().max(0).values.numpy(), SEMI, atol=0.03)
    assert not np.allclose(v.abs().max(0).values.numpy(), SEMI, atol=0.03)


# -- CLI -------------------------------------------------------------------------------------------------
def _cli(tmp_path, *args):
    return subprocess.run([sys.executable, "-m", "moremouse.cli.reconstruct", f"hydra.run.dir={tmp_path / 'h'}",
                           "progress=false", "mesh.resolution=32", "mesh.coarse=12", "views.resolution=32", *args],
                          capture_output=True, text=True, timeout=300)


@pytest.mark.slow
def test_cli_end_to_end_alias_and_errors(ckpt, tmp_path):
    Image.fromarray(blob_image()[0]).save(tmp_path / "m.png")
    r = _cli(tmp_path, f"ckpt={ckpt}", f"input={tmp_path / 'm.png'}", f"out={tmp_path / 'o'}")
    assert r.returncode == 0, r.stderr[-3000:]
    assert "1 reconstructed" in r.stdout and (tmp_path / "o" / "m" / "mesh.glb").is_file()
    r = _cli(tmp_path, f"ckpt_path={ckpt}", f"input={tmp_path / 'm.png'}", f"out={tmp_path / 'o'}")
    assert r.returncode == 0 and "1 already complete" in r.stdout
    r = _cli(tmp_path, f"ckpt_path={ckpt}", f"input={tmp_path / 'm.png'}", f"out={tmp_path / 'o2'}", "mesh.level=1e6",
             "mask=grabcut", "+segmenter.options.box=[30,25,100,75]")
    assert r.returncode == 1 and "every frame failed" in r.stderr and "no surface" in r.stdout
    run = json.loads((tmp_path / "o2" / "run.json").read_text())
    assert run["settings"]["mask"]["options"] == {"box": [30, 25, 100, 75]}
    r = _cli(tmp_path, f"ckpt_path={tmp_path / 'missing.ckpt'}", f"input={tmp_path / 'm.png'}")
    assert r.returncode == 2 and "checkpoint not found" in r.stderr
    r = _cli(tmp_path, f"ckpt_path={ckpt}", f"input={tmp_path / 'm.png'}", "mask=nothing_like_this")
    assert r.returncode == 2 and "not a file, a folder, nor a segmenter key" in r.stderr


def test_console_script_is_declared():
    try:
        import tomllib
    except ModuleNotFoundError:  # Python 3.10
        import tomli as tomllib

    with open(Path(__file__).parents[1] / "pyproject.toml", "rb") as f:
        scripts = tomllib.load(f)["project"]["scripts"]
    assert scripts["moremouse-reconstruct"] == "moremouse.cli.reconstruct:main"
    from moremouse.cli.reconstruct import main

    assert callable(main)


# -- the real frame-0 views ------------------------------------------------------------------------------
REAL_TILES = "real/markerless_mouse_1/frame0_mammal/frame0_6views_640x569"


@pytest.mark.assets(*(f"{REAL_TILES}/view{k}_orig.png" for k in range(6)))
def test_real_frame0_views_with_the_builtin_segmenter(ckpt, tmp_path, assets_root):
    tiles = assets_root / REAL_TILES
    s = run_reconstruction(config(ckpt, tiles, tmp_path / "out", pattern="*_orig.png"))
    assert s["ok"] == 6 and s["failed"] == 0, s["failed_frames"]
    for k in range(6):
        rec = json.loads((tmp_path / "out" / f"view{k}_orig" / "frame.json").read_text())
        assert rec["mask_source"] == "segmenter grabcut" and rec["image_size"] == [640, 569]
        mask = np.asarray(Image.open(tmp_path / "out" / f"view{k}_orig" / "mask.png"))
        assert 0.005 < (mask[..., 0] > 127).mean() < 0.25  # an animal-sized region, not the arena
