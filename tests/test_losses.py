"""Loss terms, the composite objective, the loss configs and the LPIPS trunk handling."""

from __future__ import annotations

import math

import pytest
import torch

from moremouse.losses import CompositeLoss, LpipsUnavailable, get_lpips
from moremouse.losses import lpips_net
from moremouse.registry import build


def _batch(seed=0, b=2, h=8, w=8, emb=True):
    g = torch.Generator().manual_seed(seed)
    d = {"rgb": torch.rand(b, h, w, 3, generator=g), "opacity": torch.rand(b, h, w, 1, generator=g),
         "depth": torch.rand(b, h, w, 1, generator=g) * 3, "mask": (torch.rand(b, h, w, 1, generator=g) > 0.5).float()}
    if emb:
        d["embedding"] = torch.rand(b, h, w, 3, generator=g)
    return d


@pytest.fixture
def no_trunk(monkeypatch, tmp_path):
    """A torch hub dir without the AlexNet checkpoint and no env override."""
    monkeypatch.delenv(lpips_net.TRUNK_ENV, raising=False)
    monkeypatch.setattr(torch.hub, "get_dir", lambda: str(tmp_path / "hub"))


def test_mse_zero_for_identical_and_hand_value():
    pred, tgt = _batch(0), _batch(1)
    mse = build("loss", "mse")
    assert mse(pred, pred).item() == 0.0
    want = ((pred["rgb"] - tgt["rgb"]) ** 2).mean() + ((pred["embedding"] - tgt["embedding"]) ** 2).mean()
    assert torch.allclose(mse(pred, tgt), want)
    rgb_only = build("loss", "mse", channels=["rgb"])
    assert torch.allclose(rgb_only(pred, tgt), ((pred["rgb"] - tgt["rgb"]) ** 2).mean())
    # embedding absent on one side -> only RGB
    del pred["embedding"]
    assert torch.allclose(mse(pred, tgt), rgb_only(pred, tgt))
    with pytest.raises(ValueError, match="none of the channels"):
        build("loss", "mse", channels=["embedding"])(pred, tgt)


def test_smooth_l1_hand_value():
    pred, tgt = _batch(0), _batch(1)
    sl1 = build("loss", "smooth_l1", beta=0.1)
    d = (pred["rgb"] - tgt["rgb"]).abs()
    want = torch.where(d < 0.1, 0.5 * d * d / 0.1, d - 0.05).mean()
    assert torch.allclose(sl1(pred, tgt), want)
    assert sl1(pred, pred).item() == 0.0


def test_depth_only_inside_mask():
    pred, tgt = _batch(0), _batch(1)
    tgt["depth"] = torch.where(tgt["mask"] > 0.5, tgt["depth"], torch.full_like(tgt["depth"], float("nan")))
    pred["depth"] = pred["depth"].requires_grad_(True)
    l1 = build("loss", "depth", norm="l1")(pred, tgt)
    m = tgt["mask"] > 0.5
    want = (pred["depth"] - tgt["depth"]).abs()[m].sum() / m.sum()
    assert torch.allclose(l1, want)
    l1.backward()
    assert torch.isfinite(pred["depth"].grad).all()
    assert (pred["depth"].grad[~m] == 0).all()
    mse = build("loss", "depth", norm="mse")(pred, tgt)
    assert torch.allclose(mse, ((pred["depth"] - tgt["depth"]) ** 2)[m].sum() / m.sum())
    # changing depth outside the mask changes nothing
    p2 = dict(pred, depth=torch.where(m, pred["depth"].detach(), torch.full_like(pred["depth"], 99.0)))
    assert torch.allclose(build("loss", "depth")(p2, tgt), l1.detach())
    empty = dict(tgt, mask=torch.zeros_like(tgt["mask"]))
    assert build("loss", "depth")(pred, empty).item() == 0.0


def test_mask_bce_clamped_and_hand_value():
    pred, tgt = _batch(0), _batch(1)
    bce = build("loss", "mask_bce", eps=1e-4)
    o, m = pred["opacity"].clamp(1e-4, 1 - 1e-4), tgt["mask"]
    want = -(m * o.log() + (1 - m) * (1 - o).log()).mean()
    assert torch.allclose(bce(pred, tgt), want, atol=1e-6)
    hard = dict(pred, opacity=(1 - tgt["mask"]).clone().requires_grad_(True))  # maximally wrong, exactly 0/1
    v = bce(hard, tgt)
    v.backward()
    assert torch.isfinite(v) and torch.isfinite(hard["opacity"].grad).all()
    assert v.item() == pytest.approx(-torch.log(torch.tensor(1e-4)).item(), rel=1e-4)


def test_opacity_entropy_peaks_at_half_and_vanishes_at_binary():
    ent = build("loss", "opacity_entropy")
    half = {"opacity": torch.full((2, 4, 4, 1), 0.5)}
    assert ent(half, {}).item() == pytest.approx(math.log(2), rel=1e-5)
    binary = {"opacity": torch.tensor([0.0, 1.0]).repeat(8).view(2, 4, 2, 1).requires_grad_(True)}
    v = ent(binary, {})
    v.backward()
    assert v.item() < 2e-3 and torch.isfinite(binary["opacity"].grad).all()
    # the gradient pushes opacity away from 0.5: below it down, above it up
    o = torch.tensor([0.3, 0.7], requires_grad=True)
    ent({"opacity": o}, {}).backward()
    assert o.grad[0] > 0 > o.grad[1]
    with pytest.raises(ValueError, match="eps"):
        build("loss", "opacity_entropy", eps=0.7)


def test_missing_key_is_a_clear_error():
    pred, tgt = _batch(0), _batch(1)
    del pred["depth"]
    with pytest.raises(ValueError, match=r"pred\['depth'\]"):
        build("loss", "depth")(pred, tgt)
    with pytest.raises(ValueError, match="norm must be"):
        build("loss", "depth", norm="l3")


def test_composite_weights_and_logs():
    pred, tgt = _batch(0), _batch(1)
    for k in ("rgb", "embedding", "opacity", "depth"):
        pred[k] = pred[k].clone().requires_grad_(True)
    comp = CompositeLoss({"mse": {"weight": 1.0}, "depth": {"weight": 0.2, "norm": "l1"},
                          "mask_bce": {"weight": 0.3}, "smooth_l1": {"weight": 0.2},
                          "rgb_only": {"name": "mse", "weight": 0.5, "channels": ["rgb"]}, "off": {"name": "mse", "weight": 0}})
    total, logs = comp(pred, tgt)
    assert set(logs) == {"mse", "depth", "mask_bce", "smooth_l1", "rgb_only", "total"}
    mse, rgb = build("loss", "mse")(pred, tgt), build("loss", "mse", channels=["rgb"])(pred, tgt)
    want = (1.0 * mse + 0.2 * build("loss", "depth")(pred, tgt) + 0.3 * build("loss", "mask_bce")(pred, tgt)
            + 0.2 * build("loss", "smooth_l1")(pred, tgt) + 0.5 * rgb)
    assert torch.allclose(total, want)
    assert torch.allclose(logs["total"], total.detach())
    total.backward()
    assert all(torch.isfinite(pred[k].grad).all() for k in ("rgb", "embedding", "opacity", "depth"))
    assert comp.lpips_status is None
    with pytest.raises(ValueError, match="needs a 'weight'"):
        CompositeLoss({"mse": {}})


def test_loss_configs_compose(no_trunk):
    from hydra import compose, initialize_config_module

    with initialize_config_module("moremouse.configs", version_base=None):
        paper = compose(config_name="loss/paper").loss
        noemb = compose(config_name="loss/no_embedding").loss
        cpu = compose(config_name="loss/cpu").loss
        cpu_noemb = compose(config_name="loss/cpu_no_embedding").loss
    w = {k: v.weight for k, v in paper.terms.items()}
    assert w == {"mse": 1.0, "lpips": 1.0, "mask_bce": 0.3, "smooth_l1": 0.2, "depth": 0.2}
    assert list(paper.terms.mse.channels) == ["rgb", "embedding"]
    assert list(noemb.terms.mse.channels) == ["rgb"]
    assert {k: v.weight for k, v in noemb.terms.items()} == w
    with pytest.raises(LpipsUnavailable, match="alexnet-owt-7be5be79.pth"):
        CompositeLoss.from_config(paper)  # the paper config refuses a random trunk
    # the CPU objective: the paper's terms, LPIPS off, a stronger mask term, plus D-SSIM
    wc = {k: v.weight for k, v in cpu.terms.items()}
    assert wc.pop("ssim") > 0 and wc.pop("surface_color") > 0 and wc == {**w, "lpips": 0.0, "mask_bce": 3.0}
    assert {k: v.weight for k, v in cpu_noemb.terms.items()} == {k: v.weight for k, v in cpu.terms.items()}
    assert list(cpu.terms.mse.channels) == ["rgb", "embedding"] and list(cpu_noemb.terms.mse.channels) == ["rgb"]
    assert set(CompositeLoss.from_config(cpu).terms) == {"mse", "mask_bce", "smooth_l1", "depth", "ssim", "surface_color"}


def test_lpips_missing_trunk_message(no_trunk, tmp_path):
    with pytest.raises(LpipsUnavailable) as exc:
        get_lpips()
    msg = str(exc.value)
    assert str(tmp_path / "hub" / "checkpoints" / "alexnet-owt-7be5be79.pth") in msg
    assert "MOREMOUSE_LPIPS_TRUNK" in msg and "allow_random_trunk" in msg
    with pytest.raises(LpipsUnavailable, match="does not exist"):
        get_lpips(trunk=str(tmp_path / "nope.pth"))


def test_lpips_random_trunk_explicit(no_trunk, caplog):
    import logging

    caplog.set_level(logging.WARNING)
    lpips_net._CACHE.clear()
    comp = CompositeLoss({"lpips": {"weight": 1.0, "allow_random_trunk": True}, "mse": {"weight": 1.0}})
    assert comp.lpips_status == lpips_net.STATUS_RANDOM
    assert "RANDOM AlexNet trunk" in caplog.text
    assert not any("lpips" in k for k in comp.state_dict())  # frozen net stays out of checkpoints
    g = torch.Generator().manual_seed(0)
    x = torch.rand(2, 64, 64, 3, generator=g)
    y = torch.rand(2, 64, 64, 3, generator=g, requires_grad=True)
    term = comp.terms["lpips"]
    assert term({"rgb": x}, {"rgb": x}).item() == pytest.approx(0.0, abs=1e-6)
    v = term({"rgb": y}, {"rgb": x})
    v.backward()
    assert v.item() > 0 and torch.isfinite(y.grad).all() and y.grad.abs().sum() > 0
    # seeded: a second build (cache cleared) gives the same network
    lpips_net._CACHE.clear()
    again = get_lpips(allow_random_trunk=True)
    assert again.distance(y.detach(), x).mean().item() == pytest.approx(v.item(), rel=1e-6)


def test_lpips_trunk_file_is_loaded(monkeypatch, tmp_path):
    """A trunk file given by env var is copied into the lpips slices (status says it is not ImageNet)."""
    import torchvision

    tv = torchvision.models.alexnet(weights=None)
    ckpt = tmp_path / "alexnet-owt-7be5be79.pth"
    torch.save(tv.state_dict(), ckpt)
    monkeypatch.setenv(lpips_net.TRUNK_ENV, str(ckpt))
    h = get_lpips()
    assert h.status.startswith("custom_trunk")  # hash differs from torchvision's file
    assert torch.equal(h.net.net.slice1[0].weight, tv.features[0].weight)
    assert torch.equal(getattr(h.net.net.slice5, "10").bias, tv.features[10].bias)
    bad = tmp_path / "bad.pth"
    torch.save({"x": torch.zeros(1)}, bad)
    monkeypatch.setenv(lpips_net.TRUNK_ENV, str(bad))
    with pytest.raises(ValueError, match="features.0.weight"):
        get_lpips()


def test_ssim_loss_is_one_minus_the_metric():
    from moremouse.metrics import ssim

    term = build("loss", "ssim")
    a, b = torch.rand(2, 16, 16, 3), torch.rand(2, 16, 16, 3)
    assert term({"rgb": a}, {"rgb": a}).item() == pytest.approx(0.0, abs=1e-5)
    assert term({"rgb": a}, {"rgb": b}).item() == pytest.approx(1 - ssim(a, b).mean().item(), rel=1e-6)
    # a faint haze on a flat background costs SSIM much more than its squared error suggests
    flat = torch.ones(1, 16, 16, 3)
    haze = flat.clone()
    haze[:, 4:12, 4:12] = 0.9
    assert term({"rgb": haze}, {"rgb": flat}).item() > 0.1 > torch.mean((haze - flat) ** 2).item()
    with pytest.raises(ValueError, match="patch_size"):
        term({"rgb": torch.rand(2, 64, 1, 3)}, {"rgb": torch.rand(2, 64, 1, 3)})
