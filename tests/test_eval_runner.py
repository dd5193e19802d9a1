"""evaluate_methods: views scored at the stored size or at ``eval.resolution`` (area-averaged GT)."""

import math

import pytest
import torch
import torch.nn.functional as F

from moremouse.baselines.base import ReconstructionMethod
from moremouse.data import DenseViewDataset
from moremouse.evaluation import EvalConfig, evaluate_methods


class WhiteImage(ReconstructionMethod):
    """Predicts an empty white view at whatever size it is asked for; records those sizes."""

    label = "white"

    def __init__(self):
        self.sizes = []

    def predict(self, input_rgb, input_mask, cameras, input_camera=None):
        self.sizes.append((cameras.width, cameras.height))
        v, h, w = len(cameras), cameras.height, cameras.width
        return {"rgb": torch.ones(v, h, w, 3), "mask": torch.zeros(v, h, w, 1)}


def _expected_psnr(root, size):
    ds = DenseViewDataset(root, "eval", num_target_views=None, deterministic=True, seed=0, input_fraction=0.75)
    mses = []
    for i in range(len(ds)):
        t = ds[i]["target_rgb"].permute(0, 3, 1, 2)
        if size is not None:
            t = F.interpolate(t, size=(size, size), mode="area")
        mses += ((1 - t) ** 2).mean(dim=(1, 2, 3)).tolist()
    return sum(-10 * math.log10(m) for m in mses) / len(mses)


@pytest.mark.parametrize("size", [None, 16])
def test_eval_resolution_renders_and_scores_at_that_size(ball_root, size):
    method = WhiteImage()
    cfg = EvalConfig(hull_resolution=16, resolution=size)
    res = evaluate_methods({"white": method}, str(ball_root), cfg, progress=False)["white"]
    side = size or 32
    assert set(method.sizes) == {(side, side)}
    assert res["psnr"] == pytest.approx(_expected_psnr(ball_root, size), rel=1e-4)
    assert res["iou"] == pytest.approx(0.0, abs=1e-6)  # an empty prediction overlaps no hull pixel


class GreyImage(WhiteImage):
    label = "grey"

    def predict(self, input_rgb, input_mask, cameras, input_camera=None):
        out = super().predict(input_rgb, input_mask, cameras, input_camera)
        return {"rgb": out["rgb"] * 0.5, "mask": out["mask"]}


def test_paired_per_view_comparison_is_written(ball_root, tmp_path):
    import csv
    import json

    from moremouse.evaluation import write_evaluation

    res = evaluate_methods({"white": WhiteImage(), "grey": GreyImage()}, str(ball_root), EvalConfig(hull_resolution=16),
                           progress=False)
    views = res["white"]["per_view"]["views"]
    assert len(views) == res["white"]["count"] == len(res["grey"]["per_view"]["psnr"])
    paths = write_evaluation(res, tmp_path, "white")
    rows = list(csv.DictReader(open(paths["per_view"])))
    # both read no image: each is also scored with the blank and shuffled inputs (method@control rows)
    assert len(rows) == 6 * len(views)
    assert {r["method"] for r in rows} == {"white", "grey", "white@blank", "white@shuffled", "grey@blank",
                                          "grey@shuffled"}
    white = [float(r["psnr"]) for r in rows if r["method"] == "white"]
    assert sum(white) / len(white) == pytest.approx(res["white"]["psnr"], rel=1e-9)
    comp = json.loads((tmp_path / "all_methods.json").read_text())["grey"]["paired_vs_white"]
    # the ball scenes are mostly white background: white beats grey on PSNR in every view
    assert comp["psnr"]["wins"] == comp["psnr"]["n"] == len(views) and comp["psnr"]["ci95"][0] > 0
    assert comp["lpips"] is None and "per_view" not in json.loads((tmp_path / "all_methods.json").read_text())["white"]
    md = (tmp_path / "summary.md").read_text()
    assert "white vs" in md and "**input-blind**: white (`white`) does not beat its blank-input control" in md
    assert json.loads((tmp_path / "summary.json").read_text())["input_blind"] == {"blank": True, "shuffled": True}
