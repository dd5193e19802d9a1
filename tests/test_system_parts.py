"""Unit tests of the training plumbing: pixel sampling, target resizing, LR schedule, RNG state."""

import random
from pathlib import Path

import numpy as np
import pytest
import torch

from moremouse.systems.optim import warmup_cosine_lambda
from moremouse.systems.rng import get_rng_state, set_rng_state
from moremouse.systems.targets import flatten_views, gather_pixels, resize_targets, sample_patches, sample_pixels


def test_sample_pixels_foreground_fraction():
    mask = torch.zeros(2, 3, 32, 32, 1)
    mask[..., 10:14, 10:14, :] = 1.0
    g = torch.Generator().manual_seed(0)
    xy, idx = sample_pixels(2, 3, 32, 32, 4000, generator=g, mask=mask, fg_fraction=0.5, dilate=0)
    assert xy.shape == (2, 3, 4000, 2) and idx.shape == (2, 3, 4000)
    inside = mask.reshape(2, 3, -1, 1).squeeze(-1).gather(2, idx)
    frac = float(inside.mean())
    expected = 0.5 + 0.5 * 16 / 1024  # half from the mask + the uniform half's share
    assert abs(frac - expected) < 0.03
    # pixel centres: x = col + 0.5, y = row + 0.5
    assert torch.allclose(xy[..., 0], (idx % 32).float() + 0.5) and torch.allclose(xy[..., 1], (idx // 32).float() + 0.5)


def test_sample_pixels_uniform_and_empty_mask():
    empty = torch.zeros(1, 1, 8, 8, 1)
    _, idx = sample_pixels(1, 1, 8, 8, 500, mask=empty, fg_fraction=0.9, generator=torch.Generator().manual_seed(1))
    assert idx.min() >= 0 and idx.max() < 64 and len(idx.unique()) > 40  # falls back to uniform


def test_sample_patches_grid_bounds_and_foreground():
    mask = torch.zeros(2, 3, 40, 30, 1)
    mask[..., 30:33, 2:4, :] = 1.0  # a blob near the bottom-left corner
    g = torch.Generator().manual_seed(0)
    xy, idx = sample_patches(2, 3, 40, 30, 6, 3, generator=g, mask=mask, fg_fraction=1.0)
    assert xy.shape == (2, 3, 36, 2) and idx.shape == (2, 3, 36)
    grid = xy.reshape(2, 3, 6, 6, 2)
    assert torch.allclose(grid[..., 1:, 0] - grid[..., :-1, 0], torch.tensor(3.0))  # stride along x
    assert torch.allclose(grid[..., 1:, :, 1] - grid[..., :-1, :, 1], torch.tensor(3.0))  # and along y
    assert xy[..., 0].min() >= 0.5 and xy[..., 0].max() <= 29.5 and xy[..., 1].max() <= 39.5  # shifted inside
    assert torch.equal(idx, (xy[..., 1] - 0.5).long() * 30 + (xy[..., 0] - 0.5).long())
    # every window (16 px) is centred on the dilated blob, so it spans the blob's rows 30-32, cols 2-3
    x0, y0 = grid[..., 0, 0, 0] - 0.5, grid[..., 0, 0, 1] - 0.5
    assert (x0 == 0).all() and (y0 <= 30).all() and (y0 + 15 >= 32).all()
    with pytest.raises(ValueError, match="does not fit"):
        sample_patches(1, 1, 16, 16, 8, 3)


def test_gather_matches_indexing():
    img = torch.rand(2, 2, 5, 6, 3)
    idx = torch.randint(0, 30, (2, 2, 7))
    out = gather_pixels({"rgb": img}, idx)["rgb"]
    assert out.shape == (2, 2, 7, 1, 3)
    b, v, k = 1, 0, 3
    i = int(idx[b, v, k])
    assert torch.equal(out[b, v, k, 0], img[b, v, i // 6, i % 6])


def test_resize_targets_keeps_object_depth():
    b, v, h = 1, 1, 8
    mask = torch.zeros(b, v, h, h, 1)
    mask[..., :4, :, :] = 1
    depth = mask * 2.0
    batch = {"target_mask": mask, "target_depth": depth, "target_rgb": torch.rand(b, v, h, h, 3)}
    out = resize_targets(batch, 4)
    assert out["rgb"].shape == (1, 1, 4, 4, 3)
    covered = out["mask"] > 0
    assert torch.allclose(out["depth"][covered], torch.tensor(2.0))  # no blending with background zeros
    assert (out["depth"][~covered] == 0).all()
    assert flatten_views(out)["rgb"].shape == (1, 4, 4, 3)


def test_warmup_cosine():
    f = warmup_cosine_lambda(10, 110, min_ratio=0.1)
    assert f(0) == pytest.approx(0.1) and f(9) == pytest.approx(1.0)
    assert f(60) == pytest.approx(0.1 + 0.9 * 0.5)
    assert f(110) == pytest.approx(0.1) and f(500) == pytest.approx(0.1)
    vals = [f(s) for s in range(10, 110)]
    assert all(a >= b for a, b in zip(vals, vals[1:]))


def test_rng_roundtrip_is_weights_only_safe(tmp_path):
    torch.manual_seed(3)
    np.random.seed(3)
    random.seed(3)
    state = get_rng_state()
    torch.save({"rng": state}, tmp_path / "s.pt")
    a = (torch.rand(3), np.random.rand(3), random.random())
    set_rng_state(torch.load(tmp_path / "s.pt", weights_only=True)["rng"])
    b = (torch.rand(3), np.random.rand(3), random.random())
    assert torch.equal(a[0], b[0]) and np.array_equal(a[1], b[1]) and a[2] == b[2]


def _tiny_system(**model_overrides):
    from omegaconf import OmegaConf

    from moremouse.systems.moremouse_system import MoReMouseSystem

    root = Path(__file__).resolve().parents[1] / "src" / "moremouse" / "configs"
    model = OmegaConf.merge(OmegaConf.load(root / "model" / "tiny.yaml"), model_overrides)
    model.decoder.upsample = 1
    loss = {"terms": {"mse": {"weight": 1.0}, "mask_bce": {"weight": 0.3}, "ssim": {"weight": 0.2}}}
    return MoReMouseSystem(model, loss, {"lr": 1e-3, "warmup_steps": 1})


@pytest.mark.filterwarnings("ignore:You are trying to `self.log")
def test_patch_training_renders_square_crops_of_the_targets(ball_root):
    from torch.utils.data import DataLoader

    from moremouse.data.dataset import DenseViewDataset

    batch = next(iter(DataLoader(DenseViewDataset(str(ball_root), "train", num_target_views=2), batch_size=2)))
    system = _tiny_system(rays_per_view=None, patch_size=12, patch_stride=2)
    torch.manual_seed(0)
    pred, target = system._render_batch(batch, random_rays=True)
    assert pred["rgb"].shape == (2, 2, 12, 12, 3) and target["rgb"].shape == (2, 2, 12, 12, 3)
    assert target["mask"].shape == (2, 2, 12, 12, 1)
    # the targets are the batch's pixels on a stride-2 grid: neighbours in the crop are 2 px apart
    img, crop = batch["target_rgb"][0, 0], target["rgb"][0, 0]
    hits = [(y, x) for y in range(img.shape[0] - 22) for x in range(img.shape[1] - 22)
            if torch.equal(img[y:y + 23:2, x:x + 23:2], crop)]
    assert hits, "the target crop is not a stride-2 window of the target image"
    torch.manual_seed(0)
    loss = system.training_step(batch, 0)
    loss.backward()
    assert torch.isfinite(loss) and system.net.decoder.tokens.grad.abs().sum() > 0


def test_image_loss_terms_refuse_scattered_rays():
    with pytest.raises(ValueError, match=r"need images.*patch_size"):
        _tiny_system(rays_per_view=64, patch_size=None)
    with pytest.raises(ValueError, match="not both"):
        _tiny_system(rays_per_view=64, patch_size=8)


def test_surface_samples_lie_on_the_target_surface(ball_root):
    """Foreground pixels lifted with the target depth land on the ball's surface, with the
    colours of the pixels they came from."""
    from torch.utils.data import DataLoader

    from moremouse.data.dataset import DenseViewDataset
    from moremouse.systems.targets import surface_samples

    batch = next(iter(DataLoader(DenseViewDataset(str(ball_root), "train", num_target_views=2), batch_size=2)))
    points, colours = surface_samples(batch, 256, keys=("rgb",), generator=torch.Generator().manual_seed(0))
    assert points.shape == (2, 256, 3) and colours.shape == (2, 256, 3)
    radius = points.norm(dim=-1)
    assert (radius - radius.median()).abs().max() < 0.05  # one sphere about the origin
    assert set(map(tuple, colours[0].tolist())) <= set(map(tuple, batch["target_rgb"][0].reshape(-1, 3).tolist()))


@pytest.mark.filterwarnings("ignore:You are trying to `self.log")
def test_surface_color_term_trains_the_features_head(ball_root):
    from torch.utils.data import DataLoader

    from moremouse.data.dataset import DenseViewDataset
    from moremouse.losses import CompositeLoss

    batch = next(iter(DataLoader(DenseViewDataset(str(ball_root), "train", num_target_views=1), batch_size=1)))
    system = _tiny_system(rays_per_view=None, patch_size=8, patch_stride=2)
    system.criterion = CompositeLoss({"surface_color": {"weight": 1.0, "samples": 64}})
    system.surface_samples = 64
    pred, target = system._render_batch(batch, random_rays=True)
    channels = 3 + (system.net.embedding_channels if "target_embedding" in batch else 0)
    assert pred["surface_features"].shape == target["surface_features"].shape == (1, 64, channels)
    loss = system.training_step(batch, 0)
    loss.backward()
    assert system.net.field.heads["features"][-1].weight.grad.abs().sum() > 0
    density = system.net.field.heads["density"][-1].weight.grad
    assert density is None or density.abs().sum() == 0  # the term reads the colour head only
