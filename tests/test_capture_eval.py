"""The real-data protocol on a capture (moremouse.evaluation.capture_set / capture_eval), checked on a
synthetic capture whose true pose is known: an oracle that renders the true mesh must match the
targets when the capture is placed from its pose parameters."""

import pytest
import torch

from moremouse.baselines.base import ReconstructionMethod
from moremouse.errors import ConfigError, InputError
from moremouse.evaluation.capture_eval import evaluate_capture
from moremouse.evaluation.capture_set import CaptureEvalConfig, CaptureEvalSet, triangulate_centre

pytestmark = pytest.mark.usefixtures("one_thread")

TINY = ["num_frames=2", "image_size=96", "frames_per_call=2", "progress=false", "+body.target_vertices=600",
        "save_vertices=true", "keep_distortion=false"]


@pytest.fixture(scope="module")
def capture(tmp_path_factory):
    from test_capture_cli import _cfg

    from moremouse.capture.pipeline import run_capture

    out = tmp_path_factory.mktemp("cap") / "cap"
    cfg = _cfg(TINY)
    run_capture(cfg, out)
    return out, cfg


class Oracle(ReconstructionMethod):
    """Renders the capture's true mesh of frame 0 as the dense-view scenes place it (Ψ_g dropped,
    vertex centroid at the origin, mm / 180)."""

    label = "oracle"

    def __init__(self, capture_root, cfg):
        from moremouse.capture.loader import CaptureSequence
        from moremouse.registry import build_from_cfg

        self.body = build_from_cfg("body", dict(cfg["body"]))
        seq = CaptureSequence(capture_root)
        params = seq.frame(0)["params"]
        v = self.body(params.local()).vertices[0]
        self.verts = (v - v.mean(0)) / 180.0
        self.renderer = build_from_cfg("renderer", {"name": "mesh", "soft_silhouette": False})

    def predict(self, input_rgb, input_mask, cameras, input_camera=None):
        out = self.renderer(self.verts, self.body.faces, cameras, background=torch.ones(3))
        return {"rgb": out["rgb"], "mask": out["alpha"]}


def _set(root, **kw):
    cfg = CaptureEvalConfig(frames=[0], resolution=48, **kw)
    return CaptureEvalSet(str(root), cfg, input_fraction=0.75, input_size=(32, 32))


@pytest.mark.slow
def test_params_placement_puts_the_true_mesh_on_the_targets(capture):
    root, cfg = capture
    ds = _set(root, placement="params")
    assert len(ds) == 6 and all(len(it.target_cameras) == 5 for it in ds.items)
    assert ds[0].target_rgb.shape == (5, 48, 48, 3) and ds[0].input_rgb.shape == (32, 32, 3)
    res = evaluate_capture({"oracle": Oracle(root, cfg)}, ds, controls=False, progress=False)["oracle"]
    assert res["iou"] > 0.93, res
    assert res["count"] == 30 and len(res["per_view"]["views"]) == 30
    # without the rotation into the body frame the same mesh lands elsewhere
    wrong = evaluate_capture({"oracle": Oracle(root, cfg)}, _set(root, placement="none"), controls=False,
                             progress=False)["oracle"]
    assert wrong["iou"] < res["iou"] - 0.1, (wrong["iou"], res["iou"])


def test_controls_and_structure(capture):
    root, cfg = capture
    ds = _set(root, placement="params", max_items=2)
    assert ds.shuffled_partner(0) != 0
    res = evaluate_capture({"oracle": Oracle(root, cfg)}, ds, controls=True, progress=False)["oracle"]
    assert set(res["controls"]) == {"blank", "shuffled"}
    assert res["controls"]["blank"]["per_view"]["views"] == res["per_view"]["views"]


def test_triangulated_centre_is_the_vertex_centroid(capture):
    from moremouse.capture.loader import CaptureSequence

    root, _ = capture
    seq = CaptureSequence(root)
    f = seq.frame(0)
    c = triangulate_centre(f["masks"], seq.cameras)
    assert (c - f["vertices"].mean(0)).norm() < 6.0  # mm: mask centroids are not the 3D centroid's projection


def test_bad_configs(capture, tmp_path):
    root, _ = capture
    with pytest.raises(ConfigError, match="unknown keys"):
        CaptureEvalConfig.from_any({"nope": 1})
    with pytest.raises(ConfigError, match="placement"):
        CaptureEvalConfig(placement="sideways")
    with pytest.raises(ConfigError, match="resolution"):
        CaptureEvalConfig(resolution=4)
    with pytest.raises(InputError):
        _set(tmp_path)  # not a capture


def test_masks_from_a_registered_segmenter(capture):
    """A capture's images segmented by a registered segmenter instead of its own masks."""
    from moremouse.evaluation.capture_eval import describe
    from moremouse.metrics import mask_iou

    root, _ = capture
    seg = _set(root, placement="params", max_items=2, segmenter={"name": "grabcut"})
    given = _set(root, placement="params", max_items=2)
    assert describe(seg)["masks"].startswith("segmenter")
    for a, b in zip(seg.items, given.items):
        assert a.target_mask.sum() > 0
        assert float(mask_iou(a.target_mask, b.target_mask).mean()) > 0.5  # GrabCut's dark-mouse prior on a grey floor
