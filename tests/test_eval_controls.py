"""Input controls (blank / shuffled input, the input-blind flag) and the mean_target reference."""

import csv
import json

import pytest
import torch

from moremouse.baselines import MeanTargetBaseline, build_methods, scene_context
from moremouse.baselines.base import ReconstructionMethod
from moremouse.cameras import orthogonal_eval_rig
from moremouse.data import DenseViewDataset
from moremouse.data.plan import plan_scenes
from moremouse.evaluation import EvalConfig, evaluate_methods, write_evaluation
from moremouse.evaluation.control_report import beats_control
from moremouse.evaluation.controls import blank_input, shuffled_index, shuffled_input
from test_data_fakes import BallSource, centred_square_mask, tiny_generation

pytestmark = pytest.mark.usefixtures("one_thread")


@pytest.fixture(scope="module")
def ball4_root(tmp_path_factory):
    """Ball dataset with 4 held-out frames (ball colours 0.5, 0.6, 0.25, 0.35 in red) x 4 views, 32 px."""
    from moremouse.data.generate import DenseViewGenerator

    root = tmp_path_factory.mktemp("dv4") / "ds"
    gen = tiny_generation(num_frames=24, train={"max_frames": 2, "sets_per_frame": 1, "views_per_scene": 4,
                                                "include_poles": True},
                          eval={"max_frames": 4, "views": ["front", "back", "left", "right"]})
    assert DenseViewGenerator(gen, {"name": "procedural"}, {"name": "synthetic", "seed": 0}, root,
                              source=BallSource()).run(progress=False)["complete"]
    return root


def _dataset(root):
    return DenseViewDataset(str(root), "eval", num_target_views=None, deterministic=True, seed=0, input_fraction=0.75)


class Constant(ReconstructionMethod):
    """Deliberately input-blind: a grey square on white and the square as mask, whatever the input."""

    label = "constant"

    def predict(self, input_rgb, input_mask, cameras, input_camera=None):
        mask = centred_square_mask(cameras, 3)
        return {"rgb": 1 - 0.3 * mask.expand(*mask.shape[:3], 3), "mask": mask}


class CopyColour(ReconstructionMethod):
    """Reads its input: a ball (slightly too small) in the input's foreground colour, with a mask
    only when the image shows something that is not background."""

    label = "copy colour"

    def __init__(self):
        self.inputs = []

    def predict(self, input_rgb, input_mask, cameras, input_camera=None):
        self.inputs.append((input_rgb.clone(), input_mask.clone(), input_camera))
        fg = (input_rgb < 0.98).any(-1)
        ball = BallSource(r=0.33).render_scene(0, cameras)["mask"]
        if not fg.any():
            return {"rgb": torch.ones_like(ball.expand(-1, -1, -1, 3)), "mask": torch.zeros_like(ball)}
        colour = input_rgb[fg].mean(0)
        return {"rgb": ball * colour + (1 - ball), "mask": ball}


class Blind(Constant):
    uses_image = False


def test_shuffled_index():
    assert [shuffled_index(i, 4) for i in range(4)] == [2, 3, 0, 1]
    assert [shuffled_index(i, 5) for i in range(5)] == [2, 3, 4, 0, 1]
    assert shuffled_index(0, 1) == 0
    with pytest.raises(ValueError):
        shuffled_index(4, 4)


def test_shuffled_input_is_the_same_view_of_the_far_scene(ball4_root):
    ds = _dataset(ball4_root)
    n = len(ds)
    assert n == 4
    for i in range(n):
        sample = ds[i]
        # input_view preprocesses exactly as __getitem__ does
        own = ds.input_view(ds.indices[i], int(sample["input_view"]))
        assert torch.equal(own["input_rgb"], sample["input_rgb"])
        assert torch.equal(own["input_K_pre"], sample["input_K_pre"])
        ctl = shuffled_input(ds, sample, i, n)
        j = (i + n // 2) % n
        ref = ds[j] if int(ds[j]["input_view"]) == int(sample["input_view"]) else None
        other = ds.input_view(ds.indices[j], int(sample["input_view"]))
        assert ctl.scene == ds.indices[j] != int(sample["scene"])
        assert torch.equal(ctl.rgb, other["input_rgb"]) and torch.equal(ctl.mask, other["input_mask"])
        assert not torch.allclose(ctl.rgb, sample["input_rgb"])  # another frame: another ball colour
        if ref is not None:
            assert torch.equal(ctl.rgb, ref["input_rgb"])
        assert torch.equal(ctl.camera.K[0], other["input_K_pre"])
        assert torch.equal(ctl.camera.R[0], sample["input_R"]) and torch.equal(ctl.camera.t[0], sample["input_t"])
        assert (ctl.camera.width, ctl.camera.height) == (sample["input_rgb"].shape[1], sample["input_rgb"].shape[0])


def test_blank_input_keeps_mask_and_camera(ball4_root):
    sample = _dataset(ball4_root)[1]
    ctl = blank_input(sample, "white")
    assert ctl.rgb.shape == sample["input_rgb"].shape and bool((ctl.rgb == 1).all())
    assert torch.equal(ctl.mask, sample["input_mask"])
    assert torch.equal(ctl.camera.K[0], sample["input_K_pre"]) and torch.equal(ctl.camera.R[0], sample["input_R"])


def test_methods_see_real_blank_and_shuffled_inputs(ball4_root):
    ds = _dataset(ball4_root)
    m = CopyColour()
    res = evaluate_methods({"copy": m, "blind": Blind()}, str(ball4_root), EvalConfig(hull_resolution=16),
                           progress=False)
    assert len(m.inputs) == 3 * len(ds)
    for i in range(len(ds)):
        sample = ds[i]
        (real, real_mask, _), (blank, blank_mask, _), (shuf, _, shuf_cam) = m.inputs[3 * i: 3 * i + 3]
        assert torch.equal(real, sample["input_rgb"]) and bool((blank == 1).all())
        assert torch.equal(blank_mask, real_mask)
        j = shuffled_index(i, len(ds))
        assert torch.equal(shuf, ds.input_view(ds.indices[j], int(sample["input_view"]))["input_rgb"])
        assert torch.equal(shuf_cam.R[0], sample["input_R"])
    assert set(res["copy"]["controls"]) == {"blank", "shuffled"} and "controls" not in res["blind"]
    assert res["copy"]["controls"]["blank"]["per_view"]["views"] == res["copy"]["per_view"]["views"]
    off = evaluate_methods({"copy": CopyColour()}, str(ball4_root), EvalConfig(hull_resolution=16, controls=False),
                           progress=False)
    assert "controls" not in off["copy"]
    # control_methods picks which image-reading methods get the controls
    a, b = CopyColour(), CopyColour()
    some = evaluate_methods({"a": a, "b": b}, str(ball4_root), EvalConfig(hull_resolution=16, control_methods=["a"]),
                            progress=False)
    assert "controls" in some["a"] and "controls" not in some["b"]
    assert len(a.inputs) == 3 * len(ds) and len(b.inputs) == len(ds)


def test_input_blind_flag_and_reports(ball4_root, tmp_path):
    res = evaluate_methods({"copy": CopyColour(), "constant": Constant(), "blind": Blind()}, str(ball4_root),
                           EvalConfig(hull_resolution=16), progress=False)
    paths = write_evaluation(res, tmp_path, "copy")
    allm = json.loads((tmp_path / "all_methods.json").read_text())
    assert allm["copy"]["input_blind"] == {"blank": False, "shuffled": False}
    assert allm["constant"]["input_blind"] == {"blank": True, "shuffled": True}
    assert "input_blind" not in allm["blind"] and "input_controls" not in allm["blind"]
    blank = allm["copy"]["input_controls"]["blank"]["real_minus_control"]
    shuf = allm["copy"]["input_controls"]["shuffled"]["real_minus_control"]
    assert blank["psnr"]["ci95"][0] > 0 and blank["iou"]["ci95"][0] > 0  # blank: white image, empty mask
    assert shuf["psnr"]["ci95"][0] > 0 and shuf["iou"]["mean_diff"] == pytest.approx(0.0)  # wrong colour only
    assert allm["constant"]["input_controls"]["blank"]["real_minus_control"]["psnr"]["mean_diff"] == 0.0
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["input_blind"] == {"blank": False, "shuffled": False}
    shuffled_psnr = allm["copy"]["input_controls"]["shuffled"]["psnr"]
    assert summary["input_controls"]["shuffled"]["psnr"] == pytest.approx(shuffled_psnr)
    md = (tmp_path / "summary.md").read_text()
    assert "## Input controls" in md and "| blank input |" in md and "| shuffled input |" in md
    assert "**input-blind**: constant (`constant`) does not beat its blank-input control" in md
    assert "**input-blind**: constant (`constant`) does not beat its shuffled-input control" in md
    assert "input used: copy colour (`copy`) beats its blank-input control" in md
    assert "**input-blind**: copy" not in md and "### blind" not in md
    rows = list(csv.DictReader(open(paths["per_view"])))
    methods = {r["method"] for r in rows}
    assert methods == {"copy", "constant", "blind", "copy@blank", "copy@shuffled", "constant@blank",
                       "constant@shuffled"}
    n_views = res["copy"]["count"]
    blank_psnr = [float(r["psnr"]) for r in rows if r["method"] == "copy@blank"]
    assert len(blank_psnr) == n_views
    assert sum(blank_psnr) / n_views == pytest.approx(res["copy"]["controls"]["blank"]["psnr"], rel=1e-9)


def test_beats_control_signs():
    assert beats_control({"psnr": {"ci95": [0.1, 0.5]}}) is True
    assert beats_control({"psnr": {"ci95": [-0.1, 0.5]}, "iou": {"ci95": [-0.01, 0.0]}}) is False
    assert beats_control({"lpips": {"ci95": [-0.2, -0.01]}}) is True  # lower LPIPS with the real input
    assert beats_control({"lpips": {"ci95": [0.01, 0.2]}}) is False
    assert beats_control({"ssim": {"ci95": [0.1, 0.2]}, "psnr": None}) is None  # SSIM alone does not decide


class CountingBall(BallSource):
    def __init__(self):
        super().__init__()
        self.rendered = []  # (frame, camera names) per call

    def render_scene(self, frame_index, cameras):
        self.rendered.append((frame_index, list(cameras.names)))
        return super().render_scene(frame_index, cameras)


def test_mean_target_renders_each_camera_once_and_averages_training_frames():
    gen = tiny_generation(resolution=16)
    train_frames = sorted({s.frame for s in plan_scenes(gen)["train"]})
    src = CountingBall()
    m = MeanTargetBaseline(generation=gen, num_frames=2, scene_source=src)
    assert not m.uses_image and len(m.frames) == 2 and set(m.frames) <= set(train_frames)
    assert m.frames == [train_frames[0], train_frames[-1]]  # evenly spread over the split
    cams = orthogonal_eval_rig(radius=2.22, fov_deg=29.86, resolution=16)
    first = m.predict(torch.ones(16, 16, 3), torch.ones(16, 16, 1), cams[[0, 1, 2]])
    later = m.predict(torch.zeros(16, 16, 3), torch.zeros(16, 16, 1), cams[[3, 2, 1]])
    full = m.predict(torch.ones(16, 16, 3), torch.ones(16, 16, 1), cams)
    per_camera = {}
    for frame, names in src.rendered:
        for name in names:
            per_camera.setdefault(name, []).append(frame)
    assert per_camera == {name: m.frames for name in cams.names}  # each camera: each frame once
    direct = [BallSource().render_scene(f, cams) for f in m.frames]
    for k in ("rgb", "mask", "embedding"):
        expected = sum(d[k] for d in direct) / len(direct)
        assert torch.allclose(full[k], expected, atol=1e-6)
        assert torch.allclose(first[k], expected[:3], atol=1e-6)
        assert torch.allclose(later[k], expected[[3, 2, 1]], atol=1e-6)
    # the mean over frames is not any single frame's render (the ball colour changes per frame)
    assert not torch.allclose(full["rgb"], direct[0]["rgb"])


def test_mean_target_builds_from_the_scene_context():
    gen = tiny_generation(resolution=16)
    ctx = scene_context({"name": "procedural"}, {"name": "synthetic", "seed": 0}, gen)
    methods = build_methods({"mt": {"name": "mean_target", "num_frames": 3, "scene_source": BallSource()}}, ctx)
    assert isinstance(methods["mt"], MeanTargetBaseline)
    assert methods["mt"].frames == sorted({s.frame for s in plan_scenes(gen)["train"]})
