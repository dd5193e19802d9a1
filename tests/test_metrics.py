"""PSNR / SSIM / IoU / LPIPS metrics, the suite, and the report writers."""

from __future__ import annotations

import csv
import json
import math

import pytest
import torch

from moremouse.losses import lpips_net
from moremouse.losses.lpips_net import lpips_or_reason
from moremouse.metrics import MetricSuite, evaluate_images, mask_iou, psnr, ssim, write_results_table, write_summary_json
from moremouse.metrics.report import read_results_csv


def _imgs(seed=0, b=3, h=32, w=32):
    g = torch.Generator().manual_seed(seed)
    return torch.rand(b, h, w, 3, generator=g)


def test_psnr_identical_is_inf_and_known_noise():
    x = _imgs()
    assert torch.isinf(psnr(x, x)).all()
    # constant offset 0.1 -> MSE 0.01 -> 20 dB exactly
    y = (x * 0.5 + 0.2)
    assert torch.allclose(psnr(y, y + 0.1), torch.full((3,), 20.0, dtype=torch.float32), atol=1e-3)
    # Gaussian noise σ=0.05 on a mid-grey image (no clipping) -> ≈ 26.02 dB
    g = torch.Generator().manual_seed(1)
    base = torch.full((2, 64, 64, 3), 0.5)
    noisy = base + 0.05 * torch.randn(base.shape, generator=g)
    assert psnr(noisy, base).mean().item() == pytest.approx(-10 * math.log10(0.05 ** 2), abs=0.1)


def test_ssim_identity_and_order():
    x = _imgs(h=48, w=48)
    assert torch.allclose(ssim(x, x), torch.ones(3), atol=1e-5)
    g = torch.Generator().manual_seed(2)
    small = (x + 0.02 * torch.randn(x.shape, generator=g)).clamp(0, 1)
    big = (x + 0.2 * torch.randn(x.shape, generator=g)).clamp(0, 1)
    assert (ssim(small, x) > ssim(big, x)).all() and (ssim(big, x) < 0.9).all()
    with pytest.raises(ValueError, match="11x11"):
        ssim(x[:, :8, :8], x[:, :8, :8])


def test_mask_iou():
    a = torch.zeros(2, 10, 10, 1)
    b = torch.zeros(2, 10, 10)
    a[0, :5] = 1  # 50 px
    b[0, 2:6] = 1  # 40 px, overlap 30 -> 30 / 60
    iou = mask_iou(a, b)
    assert iou[0].item() == pytest.approx(0.5)
    assert iou[1].item() == 1.0  # both empty agree
    with pytest.raises(ValueError, match="masks must be"):
        mask_iou(torch.zeros(10, 10), torch.zeros(10, 10))


def test_evaluate_images_without_lpips(monkeypatch, tmp_path):
    monkeypatch.delenv(lpips_net.TRUNK_ENV, raising=False)
    monkeypatch.setattr(torch.hub, "get_dir", lambda: str(tmp_path / "hub"))
    handle, reason = lpips_or_reason()
    assert handle is None and "alexnet-owt-7be5be79.pth" in reason
    x, y = _imgs(0), _imgs(1)
    m = (x[..., :1] > 0.5).float()
    res = evaluate_images(x, y, m, m, lpips=handle, lpips_reason=reason)
    assert res["mean"]["lpips"] is None and res["lpips_reason"] == reason
    assert res["per_image"]["iou"] == [1.0, 1.0, 1.0]
    assert res["mean"]["psnr"] == pytest.approx(float(psnr(x, y).double().mean()))
    assert len(res["per_image"]["ssim"]) == 3 and res["count"] == 3
    res2 = evaluate_images(x, y)
    assert res2["mean"]["iou"] is None and res2["iou_reason"] == "no masks given"


def test_suite_with_random_trunk(monkeypatch, tmp_path):
    monkeypatch.delenv(lpips_net.TRUNK_ENV, raising=False)
    monkeypatch.setattr(torch.hub, "get_dir", lambda: str(tmp_path / "hub"))
    handle, status = lpips_or_reason(allow_random_trunk=True)
    assert status == lpips_net.STATUS_RANDOM
    suite = MetricSuite(lpips=handle)
    x, y = _imgs(0, b=2, h=64, w=64), _imgs(1, b=2, h=64, w=64)
    r1 = suite.update(x, y)
    suite.update(y, y, (y[..., :1] > 0.5), (y[..., :1] > 0.5))
    s = suite.summary()
    assert s["lpips_status"] == lpips_net.STATUS_RANDOM and s["count"] == 4
    assert s["lpips"] == pytest.approx(sum(r1["per_image"]["lpips"]) / 4, rel=1e-5)  # identical pairs give 0
    assert s["iou"] == 1.0 and math.isinf(s["psnr"])


def test_report_round_trip(tmp_path):
    results = {
        "Ours": {"psnr": 17.987, "ssim": 0.9352, "lpips": 0.1001, "iou": 0.6071},
        "TripoSR": {"psnr": 15.837, "ssim": 0.9202, "lpips": 0.1453, "iou": 0.4474},
        "NoLPIPS": {"psnr": 18.5, "ssim": 0.90, "lpips": None, "iou": float("nan")},
    }
    paths = write_results_table(results, tmp_path / "out", stem="table1")
    back = read_results_csv(paths["csv"])
    assert back["Ours"] == results["Ours"] and back["NoLPIPS"]["lpips"] is None and back["NoLPIPS"]["iou"] is None
    md = paths["md"].read_text().splitlines()
    assert md[0].startswith("| Method | PSNR ↑ | SSIM ↑ | LPIPS ↓ | IoU ↑")
    rows = {line.split("|")[1].strip(): [c.strip() for c in line.split("|")[2:-1]] for line in md[2:]}
    assert rows["NoLPIPS"][0] == "**18.500**" and rows["Ours"][1] == "**0.9352**"
    assert rows["Ours"][2] == "**0.1001**" and rows["TripoSR"][2] == "0.1453"  # LPIPS: lower is best
    assert rows["NoLPIPS"][2] == "—" and rows["Ours"][3] == "**0.6071**"
    from PIL import Image

    with Image.open(paths["png"]) as im:
        assert im.format == "PNG" and im.width > 100 and im.height > 100
    assert not [p for p in (tmp_path / "out").iterdir() if p.name.startswith(".")]  # no temp files left


def test_summary_json(tmp_path):
    p = write_summary_json(tmp_path / "s.json", {"psnr": float("inf"), "ssim": 0.9, "lpips": None,
                                                 "lpips_reason": "unavailable: no trunk", "iou": 0.6,
                                                 "lpips_status": "unavailable"}, notes={"split": "eval"})
    d = json.loads(p.read_text())
    assert {"psnr", "ssim", "lpips", "iou"} <= set(d)
    assert d["psnr"] is None and "non-finite" in d["psnr_reason"]
    assert d["lpips"] is None and d["lpips_reason"] == "unavailable: no trunk"
    assert d["ssim"] == 0.9 and d["iou"] == 0.6 and d["notes"] == {"split": "eval"}
    assert d["lpips_status"] == "unavailable"


def test_paired_difference_hand_values():
    from moremouse.metrics import paired_difference

    c = paired_difference([3.0, 2.0, 4.0], [1.0, 2.0, 1.0])
    assert c["mean_diff"] == pytest.approx(5 / 3) and c["wins"] == 2 and c["ties"] == 1 and c["n"] == 3
    sd = ((1 / 3) ** 2 + (5 / 3) ** 2 + (4 / 3) ** 2) ** 0.5 / 2 ** 0.5
    assert c["ci95"] == pytest.approx([5 / 3 - 1.96 * sd / 3 ** 0.5, 5 / 3 + 1.96 * sd / 3 ** 0.5])
    lower = paired_difference([0.1, 0.3], [0.2, 0.2], higher_is_better=False)  # LPIPS: lower wins
    assert lower["wins"] == 1 and lower["mean_diff"] == pytest.approx(0.0)
    assert paired_difference([float("inf"), 1.0], [2.0, 0.5])["n"] == 1  # non-finite pairs left out
    assert paired_difference([], []) is None
    with pytest.raises(ValueError, match="share the views"):
        paired_difference([1.0], [1.0, 2.0])


def test_paired_difference_ci_over_groups():
    from moremouse.metrics import paired_difference

    # two frames x two views: the interval is over the two frame means (+1 and +3), not four views
    c = paired_difference([2.0, 2.0, 4.0, 4.0], [1.0, 1.0, 1.0, 1.0], groups=[7, 7, 9, 9])
    assert c["n"] == 4 and c["n_groups"] == 2 and c["mean_diff"] == pytest.approx(2.0)
    assert c["ci95"] == pytest.approx([2.0 - 1.96 * 2 ** 0.5 / 2 ** 0.5, 2.0 + 1.96])
