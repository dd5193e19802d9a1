"""DenseViewDataset samples, collate, camera rebuild; datamodule auto-generation with the real
body / pose prior / mesh renderer / embedding on a tiny config."""

import numpy as np
import pytest
import torch

from moremouse.data import DenseViewDataModule, DenseViewDataset, cameras_from_sample, collate_scenes
from moremouse.data.preprocess import mask_centroid_extent
from moremouse.registry import build
from test_data_fakes import tiny_generation

BODY, PRIOR = {"name": "procedural"}, {"name": "synthetic", "seed": 0}


def test_sample_shapes_ranges_and_distinct_views(ball_root):
    ds = build("dataset", "dense_view", root=str(ball_root), split="train", num_target_views=1, input_fraction=0.5)
    assert len(ds) == 6
    for i in range(len(ds)):
        s = ds[i]
        assert s["input_view"].item() not in s["target_views"].tolist()
    s = ds[0]
    assert s["input_rgb"].shape == (32, 32, 3) and s["input_mask"].shape == (32, 32, 1)
    assert s["target_rgb"].shape == (1, 32, 32, 3) and s["target_mask"].shape == (1, 32, 32, 1)
    assert s["target_depth"].shape == (1, 32, 32, 1) and s["target_embedding"].shape == (1, 32, 32, 3)
    assert s["target_normal"].shape == (1, 32, 32, 3)
    assert s["target_K"].shape == (1, 3, 3) and s["target_R"].shape == (1, 3, 3) and s["target_t"].shape == (1, 3)
    for k in ("input_rgb", "input_mask", "target_rgb", "target_mask", "target_embedding"):
        assert 0 <= s[k].min() and s[k].max() <= 1, k
    assert s["target_normal"].abs().max() <= 1
    fg = s["target_mask"][..., 0] > 0.5
    d = s["target_depth"][..., 0][fg]
    assert (d > 2.22 - 0.36).all() and (d < 2.22).all()  # the ball at the origin seen from r = 2.22
    # preprocessed input: centroid at the centre, extent = fraction of the side
    c, ext = mask_centroid_extent(s["input_mask"][None])
    assert torch.allclose(c[0], torch.tensor([16.0, 16.0]), atol=0.7) and abs(ext.item() - 16) <= 1.5
    # stored target cameras reproduce the stored images: the origin projects to the mask centroid
    cams = cameras_from_sample(s)
    uv, _ = cams.project(torch.zeros(1, 3))
    ct, _ = mask_centroid_extent(s["target_mask"])
    assert torch.allclose(uv[:, 0], ct, atol=0.5)
    inp = cameras_from_sample(s, "input", preprocessed=True)
    assert torch.allclose(inp.K[0], s["input_transform"] @ s["input_K"])


def test_more_targets_collate_and_deterministic_eval(ball_root):
    ds = DenseViewDataset(str(ball_root), "train", num_target_views=3)
    s = ds[2]
    views = [s["input_view"].item(), *s["target_views"].tolist()]
    assert len(set(views)) == 4 and s["target_rgb"].shape[0] == 3
    batch = collate_scenes([ds[0], ds[1]])
    assert batch["target_rgb"].shape == (2, 3, 32, 32, 3) and batch["input_rgb"].shape == (2, 32, 32, 3)
    assert len(cameras_from_sample(batch, batch_index=1)) == 3
    ev = DenseViewDataset(str(ball_root), "eval", deterministic=True)
    assert len(ev) == 2 and torch.equal(ev[1]["target_views"], ev[1]["target_views"])
    assert ev[0]["input_view"] == ev[0]["input_view"]
    with pytest.raises(ValueError, match="num_target_views"):
        DenseViewDataset(str(ball_root), "train", num_target_views=4)
    # None: every view but the input (4 orthogonal held-out views -> 3 targets)
    assert DenseViewDataset(str(ball_root), "eval", num_target_views=None).num_target_views == 3
    with pytest.raises(FileNotFoundError, match="manifest"):
        DenseViewDataset(str(ball_root / "nope"), "train")


def test_datamodule_generates_on_first_use(tmp_path):
    data = {"name": "dense_view_datamodule", "root": None,
            "generation": tiny_generation(num_frames=12, resolution=32, scenes_per_shard=2,
                                          train={"max_frames": 2, "sets_per_frame": 2, "views_per_scene": 4},
                                          eval={"max_frames": 2}),
            "sample": {"num_target_views": 1, "input_fraction": 0.75},
            "loader": {"batch_size": 2, "num_workers": 0, "val_scenes": 1}}
    dm = DenseViewDataModule(data, BODY, PRIOR, str(tmp_path / "data"), progress=False)
    assert not dm.root.exists()
    dm.prepare_data()
    assert (dm.root / "manifest.json").is_file() and dm.root.parent == tmp_path / "data"
    dm.setup("fit")
    batch = next(iter(dm.train_dataloader()))
    assert batch["target_rgb"].shape == (2, 1, 32, 32, 3) and batch["input_rgb"].shape == (2, 32, 32, 3)
    assert len(dm.datasets["train"]) == 4 and len(dm.datasets["val"]) == 1 and len(dm.datasets["test"]) == 2
    # the real mouse is rendered: visible, centred near the image centre, embedding differs from rgb
    m = batch["target_mask"]
    assert m.flatten(1).max(1).values.min() > 0.9
    assert (batch["target_embedding"] - batch["target_rgb"]).abs().max() > 0.1
    assert batch["target_depth"][m > 0.5].min() > 1.0
    fg = (batch["target_mask"] > 0.5).squeeze(-1)
    assert (batch["target_normal"].norm(dim=-1)[fg] > 0.5).float().mean() > 0.95
    val = next(iter(dm.val_dataloader()))
    assert val["target_rgb"].shape[0] == 1
