"""Input-dependence diagnostics (moremouse.evaluation.diagnostics*) on tiny random-init checkpoints
of the ball dataset (``ball_root``): no training run, seconds per test."""

import json
import math
import os
import subprocess
import sys

import pytest
import torch

from moremouse.evaluation import diagnostics as D
from moremouse.evaluation.diagnostics_inputs import collect_predictions, evenly_spaced, input_dependence
from moremouse.evaluation.diagnostics_model import (MODULE_GROUPS, choose_alpha, cross_attention_stats, r2_scores,
                                                    ridge_fit, ridge_predict, viewpoint_targets)

pytestmark = [pytest.mark.usefixtures("one_thread"), pytest.mark.filterwarnings("ignore:You are trying to `self.log")]

MODEL = {"encoder": {"name": "vit_tiny", "image_size": 32, "patch_size": 8, "dim": 32, "depth": 1, "heads": 2},
         "decoder": {"name": "transformer", "plane_size": 4, "channels": 32, "num_layers": 2, "num_heads": 2,
                     "head_dim": 16, "out_channels": 8, "upsample": 2},
         "field": {"name": "multihead_mlp", "radius": 0.87, "width": 16, "trunk_layers": 2, "head_layers": 1,
                   "embedding_channels": 3, "heads": ["density", "features"]},
         "renderer": {"name": "nerf", "radius": 0.87, "num_samples": 8, "background": "white"},
         "render_resolution": 16, "patch_size": 12, "patch_stride": 2}
LOSS = {"terms": {"mse": {"weight": 1.0, "channels": ["rgb", "embedding"]}, "mask_bce": {"weight": 0.3},
                  "depth": {"weight": 0.2}, "ssim": {"weight": 1.0}, "lpips": {"weight": 0.0}}}
SETTINGS = dict(D.DEFAULT_SETTINGS, batch_size=2)


def make_checkpoint(path, step=0, constant=False, seed=0, **model_over):
    """A Lightning-like checkpoint (state_dict, hyper_parameters, global_step) of a random-init
    system; ``constant`` zeroes every cross-attention output projection (the decoder then never
    sees the image: an input-independent model)."""
    from moremouse.registry import build

    torch.manual_seed(seed)
    system = build("system", "moremouse", model={**MODEL, **model_over}, loss=LOSS,
                   optim={"lr": 1e-3, "warmup_steps": 1})
    if constant:
        with torch.no_grad():
            for blk in system.net.decoder.blocks:
                blk.cross_attn.to_out.weight.zero_()
                blk.cross_attn.to_out.bias.zero_()
    torch.save({"state_dict": system.state_dict(), "hyper_parameters": dict(system.hparams), "global_step": step}, path)
    return path


@pytest.fixture(scope="module")
def ckpts(tmp_path_factory):
    d = tmp_path_factory.mktemp("diag_ckpt")
    return {"plain": make_checkpoint(d / "plain.ckpt"), "constant": make_checkpoint(d / "constant.ckpt", constant=True),
            "lift": make_checkpoint(d / "lift.ckpt", frame="input_view", lift="project")}


@pytest.fixture(scope="module")
def summary(ckpts, ball_root):
    return D.to_json(D.run_diagnostics(ckpts["plain"], ball_root, SETTINGS, scenes=None, resolution=16,
                                       probe_samples=16))


def _numbers(x):
    if isinstance(x, dict):
        for v in x.values():
            yield from _numbers(v)
    elif isinstance(x, list):
        for v in x:
            yield from _numbers(v)
    elif isinstance(x, (int, float)) and not isinstance(x, bool):
        yield x


def test_every_measurement_has_its_keys_and_finite_values(summary):
    assert all(math.isfinite(v) for v in _numbers(summary))
    assert summary["scenes"] == [0, 1] and summary["model"]["frame"] == "world"
    dep = summary["input_dependence"]
    assert dep["n_scenes"] == 2 and dep["n_views"] == 6 and set(dep["real"]) == {"psnr", "iou"}
    for c in ("blank", "shuffled"):
        assert {"psnr", "iou", "real_minus_control", "interval_above_zero", "triplane_rel_change"} <= set(dep[c])
        for k in ("psnr", "iou"):
            d = dep[c]["real_minus_control"][k]
            assert {"mean_diff", "ci95", "n", "n_groups"} <= set(d) and d["n_groups"] == 2
        assert dep[c]["triplane_rel_change"]["mean"] > 0  # random init: the image reaches the triplanes
    pv = summary["pose_variation"]
    assert pv["n_scene_pairs"] == 1 and 2 <= pv["n_view_pairs"] <= 3 and 0 <= pv["gt_iou_mean"] <= 1
    assert 0 <= pv["pred_iou_mean"] <= 1 and isinstance(pv["within_tolerance"], bool)
    emb = summary["embedding"]
    assert emb["available"] and emb["real"] is not None and emb["real_minus_blank"]["n"] == 6
    groups = summary["gradients"]["groups"]
    expected = {g for g, _ in MODULE_GROUPS} - {"lifter", "camera_token"}
    assert expected <= set(groups) and summary["gradients"]["batch_size"] == 2
    # every group gets a gradient from the loss (a norm is >= 0 anyway: > 0 is the check)
    assert {g: v["grad_norm"] for g, v in groups.items() if not v["grad_norm"] > 0} == {}
    assert all(v["weight_norm"] > 0 for v in groups.values())
    blocks = summary["cross_attention"]["blocks"]
    assert [b["block"] for b in blocks] == [0, 1]
    assert all(b["output_over_residual"] > 0 and b["real_vs_blank"] > 0 for b in blocks)
    probe = summary["viewpoint_probe"]
    assert probe["n_train"] == 16 and probe["n_heldout"] == 8 and probe["n_train_heldout"] == 8
    assert all(v is not None for v in probe["r2_train"].values())
    # the held-out rig is horizontal: azimuth scored, elevation constant (R² undefined)
    assert probe["r2_heldout"]["cos_az"] is not None and probe["r2_heldout"]["elevation"] is None
    assert set(summary["flags"]) == {"blank_interval_above_zero", "shuffled_interval_above_zero",
                                     "pose_variation_within_tolerance"}


def test_constant_model_blank_control_gives_zero_difference(ckpts, ball_root):
    from moremouse.baselines.moremouse_method import load_network

    net = load_network(str(ckpts["constant"]))
    ds = D.make_dataset(ball_root, "eval", SETTINGS)
    dep = input_dependence(collect_predictions(net, ds, [0, 1], resolution=16))
    for c in ("blank", "shuffled"):
        for k in ("psnr", "iou"):
            d = dep[c]["real_minus_control"][k]
            assert d["mean_diff"] == 0 and d["ci95"] == [0, 0]
        assert dep[c]["triplane_rel_change"]["max"] == 0 and not dep[c]["interval_above_zero"]
    from moremouse.evaluation.diagnostics_inputs import real_input
    from moremouse.evaluation.controls import blank_input

    pairs = [{"real": real_input(s), "blank": blank_input(s, ds.background)} for s in (ds[0], ds[1])]
    stats = cross_attention_stats(net, pairs)
    assert all(b["output_over_residual"] == 0 and b["real_vs_blank"] == 0 for b in stats["blocks"])


def test_lifted_input_view_model_reads_its_input(ckpts, ball_root):
    from moremouse.baselines.moremouse_method import load_network

    net = load_network(str(ckpts["lift"]))
    ds = D.make_dataset(ball_root, "eval", SETTINGS)
    dep = input_dependence(collect_predictions(net, ds, [0, 1], resolution=16))
    assert dep["blank"]["triplane_rel_change"]["min"] > 0 and math.isfinite(dep["real"]["psnr"])
    from moremouse.evaluation.diagnostics_inputs import real_input
    from moremouse.evaluation.controls import blank_input

    stats = cross_attention_stats(net, [{"real": real_input(ds[0]), "blank": blank_input(ds[0], ds.background)}])
    assert stats["blocks"][0]["residual_real_vs_blank"] > 0  # the lift puts the image into the queries


@pytest.mark.parametrize("dim", [8, 400])  # primal (D < N) and dual (D > N) ridge
def test_ridge_probe_recovers_a_linear_code(dim):
    g = torch.Generator().manual_seed(0)
    Y = torch.randn(300, 3, generator=g)
    A = torch.randn(3, dim, generator=g)
    X = Y @ A + 0.01 * torch.randn(300, dim, generator=g) + 5.0
    alpha = choose_alpha(X[:200], Y[:200])
    model = ridge_fit(X[:200], Y[:200], alpha)
    r2 = r2_scores(Y[200:], ridge_predict(model, X[200:]))
    assert all(v > 0.99 for v in r2), (alpha, r2)
    # unrelated features do not explain the targets out of sample
    noise = torch.randn(300, dim, generator=g)
    model = ridge_fit(noise[:200], Y[:200], choose_alpha(noise[:200], Y[:200]))
    r2 = r2_scores(Y[200:], ridge_predict(model, noise[200:]))
    assert all(v < 0.2 for v in r2)
    assert r2_scores(torch.ones(5, 1), torch.zeros(5, 1)) == [None]


def test_viewpoint_targets_and_scene_choice():
    t = viewpoint_targets(torch.tensor([[2.0, 0, 0], [0, 3.0, 0], [0, 0, 1.0]]))
    assert torch.allclose(t, torch.tensor([[1.0, 0, 0], [0, 1.0, 0], [1.0, 0, math.pi / 2]], dtype=t.dtype), atol=1e-6)
    assert evenly_spaced(48, 8) == [0, 7, 13, 20, 27, 34, 40, 47]
    assert evenly_spaced(3, 8) == [0, 1, 2] and evenly_spaced(5, None) == list(range(5)) and evenly_spaced(5, 1) == [0]


def test_data_root_resolution(tmp_path, monkeypatch, ball_root):
    monkeypatch.setenv("MOREMOUSE_CACHE", str(tmp_path / "cache"))
    with pytest.raises(FileNotFoundError, match="--data-root"):
        D.resolve_data_root(None)
    data = tmp_path / "cache" / "data"
    (data / "dense_view-aaa").symlink_to(ball_root, target_is_directory=True)
    assert D.resolve_data_root(None) == data / "dense_view-aaa"
    (data / "dense_view-bbb").symlink_to(ball_root, target_is_directory=True)
    with pytest.raises(ValueError, match="ambiguous.*dense_view-aaa, dense_view-bbb"):
        D.resolve_data_root(None)
    from omegaconf import OmegaConf

    assert D.resolve_data_root(None, OmegaConf.create({"data": {"root": str(ball_root)}})) == ball_root
    assert D.resolve_data_root(str(ball_root)) == ball_root
    with pytest.raises(FileNotFoundError, match="manifest"):
        D.resolve_data_root(str(tmp_path))
    assert D.main([str(tmp_path / "missing.ckpt")]) == 2


def test_checkpoint_listing(tmp_path, ckpts):
    import shutil

    d = tmp_path / "run" / "checkpoints"
    d.mkdir(parents=True)
    shutil.copy(ckpts["plain"], d / "step0000002.ckpt")
    ck = torch.load(ckpts["plain"], weights_only=True)
    torch.save({**ck, "global_step": 4}, d / "last.ckpt")
    shutil.copy(d / "last.ckpt", d / "step0000004.ckpt")
    assert [(s, p.name) for s, p in D.list_checkpoints(d)] == [(2, "step0000002.ckpt"), (4, "step0000004.ckpt")]
    assert D.resolve_checkpoint(str(tmp_path / "run")) == (d / "last.ckpt", tmp_path / "run")
    assert D.resolve_checkpoint(str(d / "step0000002.ckpt")) == (d / "step0000002.ckpt", tmp_path / "run")


@pytest.mark.slow
def test_cli_prints_json_last_line_with_curve(tmp_path, ckpts, ball_root):
    run = tmp_path / "run"
    (run / "checkpoints").mkdir(parents=True)
    make_checkpoint(run / "checkpoints" / "step0000002.ckpt", step=2, seed=1)
    make_checkpoint(run / "checkpoints" / "last.ckpt", step=4, seed=2)
    (run / "csv" / "version_0").mkdir(parents=True)
    (run / "csv" / "version_0" / "metrics.csv").write_text("epoch,step,time,train/loss\n0,0,100.0,1.0\n0,4,102.0,0.5\n")
    out = tmp_path / "d.json"
    env = dict(os.environ, OMP_NUM_THREADS="1", MOREMOUSE_CACHE=str(tmp_path / "cache"))
    r = subprocess.run([sys.executable, "-m", "moremouse.evaluation.diagnostics", str(run),
                        "--data-root", str(ball_root), "--scenes", "2", "--out", str(out), "--curve", "--curve-scenes", "2", "--resolution", "16",
                        "--probe-samples", "8"], capture_output=True, text=True, env=env, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    last = json.loads(r.stdout.strip().splitlines()[-1])
    assert last == json.loads(out.read_text())
    assert last["checkpoint"].endswith("last.ckpt") and last["model"]["global_step"] == 4
    points = last["curve"]["points"]
    assert [p["step"] for p in points] == [2, 4] and last["curve"]["seconds_per_step"] == pytest.approx(0.5)
    assert points[1]["wall_s"] == pytest.approx(2.0)
    assert all(p[c][k]["mean_diff"] is not None for p in points for c in ("blank", "shuffled") for k in ("psnr", "iou"))


def test_diagnostics_are_deterministic(summary, ckpts, ball_root):
    again = D.to_json(D.run_diagnostics(ckpts["plain"], ball_root, SETTINGS, scenes=None, resolution=16,
                                        probe_samples=16))
    assert {k: v for k, v in again.items() if k != "seconds"} == {k: v for k, v in summary.items() if k != "seconds"}
