"""The retrieval references (issue #19): ``retrieval`` (nearest training pose to the input mask, from
the input camera) and ``retrieval_oracle`` (the training pose that best matches the true target
masks), on a tiny procedural-mouse dataset: the contract, exact lookup of a training pose, the tie
rule, oracle >= retrieval, input dependence, and the default method lists that run them."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from omegaconf import OmegaConf

import moremouse.configs
from moremouse.baselines import RetrievalBaseline, RetrievalOracle, build_methods, scene_context
from moremouse.baselines.contract_check import ContractCall, check_method, synthetic_input
from moremouse.baselines.retrieval import area_resize, search_shape
from moremouse.cameras import Cameras, orthogonal_eval_rig
from moremouse.data import DenseViewDataset
from moremouse.data.dataset import cameras_from_sample
from moremouse.data.preprocess import preprocess_input, transform_intrinsics
from moremouse.errors import ConfigError, InputError
from moremouse.metrics.image import mask_iou
from moremouse.registry import REGISTRY
from test_data_fakes import BallSource, tiny_generation

pytestmark = pytest.mark.usefixtures("one_thread")

BODY = {"name": "procedural"}
PRIOR = {"name": "synthetic", "seed": 0}
#: 900 frames: the training third (0..299) gives 4 candidates a second apart, distinct poses
GEN = tiny_generation(num_frames=900, train={"max_frames": 4, "sets_per_frame": 1, "views_per_scene": 4,
                                             "include_poles": True},
                      eval={"max_frames": 3, "views": ["front", "back", "left", "right"]})
CONFIGS = Path(moremouse.configs.__file__).parent


@pytest.fixture(scope="module")
def retrieval():
    return RetrievalBaseline(BODY, PRIOR, GEN, device="cpu")


@pytest.fixture(scope="module")
def mouse_root(tmp_path_factory):
    """The procedural mouse at 32 px: 4 training frames x 4 views, 3 held-out frames x 4 orthogonal views."""
    from moremouse.data.generate import DenseViewGenerator

    root = tmp_path_factory.mktemp("dv_mouse") / "ds"
    assert DenseViewGenerator(GEN, BODY, PRIOR, root, device="cpu").run(progress=False)["complete"]
    return root


@pytest.fixture(scope="module")
def oracle(mouse_root):
    return build_methods({"o": {"name": "retrieval_oracle", "device": "cpu"}},
                         scene_context(BODY, PRIOR, GEN, mouse_root))["o"]


def input_of(source, frame, view="front", size=64, rendered=160):
    """Frame ``frame`` seen by one evaluation camera (``rendered`` px), preprocessed to a ``size`` px
    evaluation input (as the dataset's 128 px views to 64 px): (rgb, mask, camera)."""
    cam = orthogonal_eval_rig(resolution=rendered, views=(view,))
    out = source.render_scene(frame, cam)
    rgb, mask, A = preprocess_input(out["rgb"][0], out["mask"][0], fraction=0.75, out_size=(size, size))
    return rgb, mask, Cameras(transform_intrinsics(cam.K[0], A)[None], cam.R, cam.t, size, size)


def predict(method, inp, cameras):
    """``method.predict`` on an ``input_of`` triple."""
    rgb, mask, camera = inp
    return method.predict(rgb, mask, cameras, camera)


def targets(size=32):
    return orthogonal_eval_rig(resolution=size, views=("back", "left", "right"))


def test_both_are_registered_and_run_by_default():
    assert {"retrieval", "retrieval_oracle"} <= set(REGISTRY.keys("baseline"))
    methods = OmegaConf.load(CONFIGS / "eval.yaml")["methods"]
    assert {k: methods[k]["name"] for k in ("retrieval", "retrieval_oracle")} == {
        "retrieval": "retrieval", "retrieval_oracle": "retrieval_oracle"}
    train = OmegaConf.load(CONFIGS / "train.yaml")
    assert list(train["eval_baselines"]) == ["template", "mean_target", "retrieval", "retrieval_oracle"]
    # moremouse-train's final evaluation gives the input controls to the final model and to retrieval
    assert list(OmegaConf.load(CONFIGS / "eval" / "train.yaml")["control_methods"]) == ["moremouse", "retrieval"]
    assert RetrievalBaseline.uses_image and not RetrievalOracle.uses_image and RetrievalOracle.needs_scene
    assert "ORACLE" in RetrievalOracle.label


def test_retrieval_meets_the_contract(retrieval):
    report = check_method(retrieval)
    assert report.ok, report.summary()
    assert report.notes["input_camera=None"].startswith("raises InputError: retrieval needs input_camera")


def test_oracle_meets_the_contract(oracle, mouse_root):
    ds = DenseViewDataset(str(mouse_root), "eval", num_target_views=None)
    cams = Cameras.from_dict(ds.reader.meta(1)["cameras"])
    rgb, mask = synthetic_input(32, 32)
    calls = [ContractCall(rgb, mask, cams[[1, 2, 3]], None, {"scene": 1, "target_views": [1, 2, 3]}),
             ContractCall(rgb, mask, cams[[3, 0]].resized(28, 20), None, {"scene": 1, "target_views": [3, 0]})]
    report = check_method(oracle, calls)
    assert report.ok, report.summary()
    assert report.notes["input_camera=None"] == "works"  # it never looks at the input


def test_a_training_pose_is_found_exactly(retrieval):
    """Input = a training frame: retrieval returns that frame, whose renders ARE the truth (IoU 1)."""
    source, frames, tgt = retrieval.poses.source, retrieval.poses.frames, targets()
    assert len(frames) == 4
    for view in ("front", "left"):
        for f in frames:
            out = predict(retrieval, input_of(source, f, view), tgt)
            match = retrieval.last_match
            assert match.frame == f, (view, f, match.scores.tolist())
            assert match.score > float(match.scores[[i for i, g in enumerate(frames) if g != f]].max())
            truth = source.render_scene(f, tgt)
            assert torch.equal(mask_iou(out["mask"], truth["mask"]), torch.ones(3, dtype=torch.float64))
            assert torch.allclose(out["rgb"], truth["rgb"]) and torch.allclose(out["embedding"], truth["embedding"])
            assert torch.allclose(out["mesh"]["vertices"], source.scene_vertices(f))  # the posed mesh, scene frame


class SamePose:
    """The wrapped mesh source with every frame showing ``frame``'s pose: every candidate ties."""

    def __init__(self, source, frame):
        self.source, self.frame, self.body = source, frame, source.body

    def scene_vertices(self, frame_index):
        return self.source.scene_vertices(self.frame)

    def render_scene(self, frame_index, cameras):
        return self.source.render_scene(self.frame, cameras)


def test_ties_break_to_the_lowest_frame(retrieval):
    frames = retrieval.poses.frames
    tied = RetrievalBaseline(generation=GEN, scene_source=SamePose(retrieval.poses.source, frames[-1]))
    predict(tied, input_of(retrieval.poses.source, frames[-1]), targets())
    assert tied.last_match.frame == frames[0] and len(set(tied.last_match.scores.tolist())) == 1
    # the same rule without meshes (a source that only renders): identical balls in every frame
    balls = RetrievalBaseline(generation=GEN, scene_source=BallSource())
    predict(balls, input_of(BallSource(), 0), targets())
    assert balls.last_match.frame == frames[0] and len(set(balls.last_match.scores.tolist())) == 1


def test_the_prediction_follows_the_input_mask_only(retrieval):
    source, frames, tgt = retrieval.poses.source, retrieval.poses.frames, targets()
    a = predict(retrieval, input_of(source, frames[0]), tgt)
    b = predict(retrieval, input_of(source, frames[2]), tgt)
    assert float((a["rgb"] - b["rgb"]).abs().max()) > 0.1 and not torch.equal(a["mask"], b["mask"])
    # it reads the mask, not the pixels: a white image with the same mask and camera gives the same renders
    rgb, mask, cam = input_of(source, frames[2])
    c = retrieval.predict(torch.ones_like(rgb), mask, tgt, cam)
    assert torch.equal(c["rgb"], b["rgb"])


def test_the_oracle_is_at_least_as_good_as_retrieval_on_the_true_target_masks(retrieval, oracle, mouse_root):
    ds = DenseViewDataset(str(mouse_root), "eval", num_target_views=None, deterministic=True)
    for i in range(len(ds)):
        s = ds[i]
        cams = cameras_from_sample(s, "target")
        kw = {"scene": int(s["scene"]), "target_views": s["target_views"].tolist()}
        camera = cameras_from_sample(s, "input", preprocessed=True)
        ours = retrieval.predict(s["input_rgb"], s["input_mask"], cams, camera)
        best = oracle.predict(s["input_rgb"], s["input_mask"], cams, **kw)
        ours_iou, best_iou = (float(mask_iou(p["mask"], s["target_mask"]).mean()) for p in (ours, best))
        assert best_iou >= ours_iou - 1e-9, (i, best_iou, ours_iou)
        # its own score is that mean IoU, and the best of all candidates'
        assert oracle.last_match.score == pytest.approx(best_iou, abs=1e-9)
        assert oracle.last_match.score == float(oracle.last_match.scores.max())


def test_the_oracle_reads_only_the_dataset_s_own_views(oracle, mouse_root):
    cams = Cameras.from_dict(DenseViewDataset(str(mouse_root), "eval", num_target_views=None).reader.meta(0)["cameras"])
    rgb, mask = synthetic_input(32, 32)
    with pytest.raises(ConfigError, match="needs scene= and target_views="):
        oracle.predict(rgb, mask, cams[[1, 2]])
    with pytest.raises(ConfigError, match="are not views"):
        oracle.predict(rgb, mask, cams[[1, 2]], scene=0, target_views=[2, 3])
    with pytest.raises(ConfigError, match="needs data_root"):
        RetrievalOracle(BODY, PRIOR, GEN)


def test_evaluation_scores_both_with_the_controls_for_retrieval(retrieval, oracle, mouse_root, tmp_path):
    from moremouse.evaluation import EvalConfig, evaluate_methods

    res = evaluate_methods({"retrieval": retrieval, "retrieval_oracle": oracle}, str(mouse_root),
                           EvalConfig(hull_resolution=16, embedding_scores=False), progress=False)
    assert set(res["retrieval"]["controls"]) == {"blank", "shuffled"} and "controls" not in res["retrieval_oracle"]
    # the blank control keeps the real mask and camera: retrieval's blank run is its real run
    assert res["retrieval"]["controls"]["blank"]["psnr"] == res["retrieval"]["psnr"]
    assert 0 < res["retrieval"]["iou"] <= 1 and 0 < res["retrieval_oracle"]["iou"] <= 1


def test_search_size_and_resampling():
    assert search_shape(64, 64, None) == (64, 64) and search_shape(64, 64, 32) == (32, 32)
    assert search_shape(20, 28, 14) == (10, 14) and search_shape(20, 28, 100) == (20, 28)
    m = torch.zeros(4, 4)
    m[:2, :2] = 1
    assert torch.equal(area_resize(m, 2, 2), torch.tensor([[1.0, 0.0], [0.0, 0.0]]))
    with pytest.raises(ConfigError, match="search_size"):
        RetrievalBaseline(generation=GEN, scene_source=BallSource(), search_size=0)


def test_a_reduced_search_still_finds_the_pose(retrieval):
    small = RetrievalBaseline(generation=GEN, scene_source=retrieval.poses.source, search_size=32)
    for f in small.poses.frames:
        predict(small, input_of(small.poses.source, f), targets(16))
        assert small.last_match.frame == f


def test_without_an_input_camera_it_is_one_clear_error(retrieval):
    rgb, mask = synthetic_input(32, 32)
    with pytest.raises(InputError, match="retrieval needs input_camera"):
        retrieval.predict(rgb, mask, targets())


def test_culled_silhouettes_equal_the_renderer_s_hard_masks(retrieval):
    from moremouse.render.mesh import MeshRenderer, is_closed, silhouette_masks

    source = retrieval.poses.source
    faces, verts = source.body.faces, retrieval.poses.vertices()
    assert is_closed(faces) and not is_closed(faces[1:])
    cams = orthogonal_eval_rig(resolution=48)
    hard = MeshRenderer(soft_silhouette=False)(verts[1], faces, cams)["mask"][..., 0] > 0.5
    assert torch.equal(silhouette_masks(verts[1], faces, cams, cull=True), hard)
    assert torch.equal(silhouette_masks(verts[1], faces, cams, cull=False), hard)
