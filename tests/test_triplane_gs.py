"""The Triplane-Gaussian analogue (model=triplane_gs*, volume_renderer triplane_gaussians, field
gaussian_mlp): shapes, output keys and ranges against the NeRF renderer, gradients, a few
optimisation steps, pixel batches against whole renders, the configs, and a CLI run whose
checkpoint loads as the ``moremouse`` evaluation method."""

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from omegaconf import OmegaConf

from moremouse.cameras import Cameras
from moremouse.models import MoReMouseNet
from moremouse.systems.targets import sample_patches, sample_pixels

pytestmark = pytest.mark.usefixtures("one_thread")

CONFIGS = Path(__file__).resolve().parents[1] / "configs"
#: a smaller tiny model for unit tests: 32 coarse points x 4 = 128 Gaussians
SMALL = {"renderer": {"point_decoder": {"num_points": 32, "width": 32, "num_layers": 1, "num_heads": 2,
                                        "head_dim": 16, "upsample": [2, 2], "up_width": 16}},
         "field": {"width": 16}, "encoder": {"dim": 32, "depth": 1, "heads": 2},
         "decoder": {"plane_size": 8, "channels": 32, "num_layers": 1, "num_heads": 2, "head_dim": 16,
                     "upsample": 2, "out_channels": 8}}


def _net(**extra):
    cfg = OmegaConf.merge(OmegaConf.load(CONFIGS / "model" / "triplane_gs_tiny.yaml"), SMALL, extra)
    torch.manual_seed(0)
    return MoReMouseNet.from_config(cfg)


def _ring(n, res, radius=2.22, elevation=0.3):
    Ks, Rs, ts = [], [], []
    f = res / 2 / math.tan(math.radians(29.86 / 2))
    for i in range(n):
        a = 2 * math.pi * i / n + 0.3
        c = torch.tensor([radius * math.cos(a), radius * math.sin(a), elevation])
        z = -c / c.norm()
        x = torch.linalg.cross(z, torch.tensor([0.0, 0.0, 1.0]))
        x = x / x.norm()
        R = torch.stack([x, torch.linalg.cross(z, x), z])
        Ks.append(torch.tensor([[f, 0, res / 2], [0, f, res / 2], [0, 0, 1.0]]))
        Rs.append(R)
        ts.append(-R @ c)
    return Cameras(torch.stack(Ks), torch.stack(Rs), torch.stack(ts), res, res)


def _encode(net, b=1, res=32, seed=0):
    g = torch.Generator().manual_seed(seed)
    img = torch.rand(b, 64, 64, 3, generator=g)
    cam = _ring(1, 64)
    return net.encode(img, cam.K.expand(b, 3, 3), cam.t.expand(b, 3), cam.R.expand(b, 3, 3))


def _spread(net, seed=1):
    """Give the zero-initialised output layers (point displacement, Gaussian offset / opacity /
    scale / rotation, as in Triplane-Gaussian) small random weights, so that every parameter has
    a gradient at the first step (at init the scales are isotropic: rotation has no effect)."""
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for lin in [net.renderer.points.out, *net.field.heads.values()]:
            lin.weight.copy_(0.3 * torch.randn(lin.weight.shape, generator=g) / lin.weight.shape[1] ** 0.5)


def test_shapes_keys_and_ranges_match_the_nerf_renderer():
    net = _net().eval()
    cams = _ring(3, 24)
    with torch.no_grad():
        tri = _encode(net, b=2)
        out = net.render(tri, cams)
        g = net.renderer.gaussians(net.conditioned_field(tri), tri)
    assert net.renderer.num_gaussians == 128 and tuple(g["means"].shape) == (2, 128, 3)
    assert torch.allclose(g["rotation"].norm(dim=-1), torch.ones(2, 128), atol=1e-5)
    assert (g["scale"] > 0).all() and (g["scale"] <= net.field.max_scale).all()
    assert ((g["means"] - g["points"]).abs() <= net.field.max_offset + 1e-6).all()
    assert set(out) == {"rgb", "embedding", "opacity", "depth", "distance"}
    shapes = {"rgb": 3, "embedding": 3, "opacity": 1, "depth": 1, "distance": 1}
    for k, c in shapes.items():
        assert tuple(out[k].shape) == (2, 3, 24, 24, c), k
    assert out["rgb"].min() >= 0 and out["rgb"].max() <= 1 + 1e-5
    assert out["embedding"].min() >= 0 and out["embedding"].max() <= 1 + 1e-5
    assert out["opacity"].min() >= 0 and out["opacity"].max() <= 1 and out["opacity"].max() > 0.05
    hit = out["opacity"] > 0.5
    assert (out["depth"] >= 0).all() and (out["depth"][hit] / out["opacity"][hit]).sub(2.22).abs().max() < 1.0
    assert (out["distance"] >= out["depth"] - 1e-5).all()  # t >= z along off-axis rays
    empty = out["opacity"] < 1e-6  # the white background where nothing is splatted
    assert torch.allclose(out["rgb"][empty.expand_as(out["rgb"])], torch.ones(()), atol=1e-5)
    # the NeRF renderer of model=tiny gives the same keys for the same call
    tiny = MoReMouseNet.from_config(OmegaConf.merge(OmegaConf.load(CONFIGS / "model" / "tiny.yaml"),
                                                    {"renderer": {"num_samples": 4}})).eval()
    with torch.no_grad():
        ref = tiny.render(_encode(tiny), cams)
    assert set(ref) == set(out)
    normals = net.render(tri, cams[:1], normals=True)["normal"]
    assert tuple(normals.shape) == (2, 1, 24, 24, 3) and normals.norm(dim=-1).max() <= 1 + 1e-4


def test_gradients_reach_every_head_the_point_decoder_and_the_encoder():
    net = _net().train()
    _spread(net)
    tri = _encode(net)
    out = net.render(tri, _ring(2, 24))
    loss = sum(out[k].mean() for k in ("rgb", "embedding", "opacity", "depth"))
    loss.backward()
    dead = [n for n, p in net.named_parameters() if p.grad is None or p.grad.abs().sum() == 0]
    assert dead == []
    for head in ("offset", "opacity", "scale", "rotation", "features"):
        assert net.field.heads[head].weight.grad.abs().sum() > 0, head
    assert net.encoder.patch.weight.grad.abs().sum() > 0 and net.renderer.points.base.grad.abs().sum() > 0


@pytest.mark.parametrize("crop", [False, True])
def test_pixel_batch_equals_the_whole_render_at_those_pixels(crop):
    net = _net(renderer={"crop_pixels": crop}).eval()
    _spread(net)
    cams = _ring(2, 40)
    mask = torch.zeros(1, 2, 40, 40, 1)
    mask[..., 12:28, 14:26, :] = 1
    with torch.no_grad():
        tri = _encode(net)
        full = net.render(tri, cams)
        for pix, idx in (sample_patches(1, 2, 40, 40, 8, 2, mask=mask, fg_fraction=1.0,
                                        generator=torch.Generator().manual_seed(3)),
                         sample_pixels(1, 2, 40, 40, 50, generator=torch.Generator().manual_seed(4))):
            part = net.render(tri, cams, pix)
            for k, x in full.items():
                ref = torch.gather(x.reshape(1, 2, 1600, -1), 2, idx.unsqueeze(-1).expand(-1, -1, -1, x.shape[-1]))
                assert part[k].shape == ref.shape
                assert torch.allclose(part[k], ref, atol=1e-5 if crop else 1e-6), (k, (part[k] - ref).abs().max())
        with pytest.raises(ValueError, match="pixel centres"):
            net.render(tri, cams, torch.full((2, 4, 2), 3.2))


def test_mixed_precision_renders_in_float32():
    """Under autocast (the paper configs train in bf16) the networks run in bf16 and the splatting in float32."""
    net = _net().train()
    with torch.autocast("cpu", dtype=torch.bfloat16):
        tri = _encode(net)
        out = net.render(tri, _ring(1, 16))
    assert out["rgb"].dtype == torch.float32 and torch.isfinite(out["rgb"]).all()
    out["rgb"].mean().backward()
    assert net.encoder.patch.weight.grad is not None


def test_a_few_steps_on_one_scene_reduce_the_loss():
    net = _net(renderer={"crop_pixels": True}).train()
    cams = _ring(2, 24)
    ys, xs = torch.meshgrid(torch.arange(24) + 0.5, torch.arange(24) + 0.5, indexing="ij")
    disc = (((xs - 12) ** 2 + (ys - 12) ** 2) < 36).float()[None, None, ..., None].expand(1, 2, 24, 24, 1)
    target = 1 - disc * torch.tensor([0.2, 0.7, 0.9])  # a tinted disc on white in both views
    img = torch.rand(1, 64, 64, 3, generator=torch.Generator().manual_seed(0))
    cam = _ring(1, 64)
    opt = torch.optim.Adam(net.parameters(), lr=3e-3)
    losses = []
    for _ in range(30):
        out = net(img, cams, input_K=cam.K, input_t=cam.t, input_R=cam.R)
        loss = (out["rgb"] - target).pow(2).mean() + (out["opacity"] - disc).pow(2).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(float(loss.detach()))
    assert all(math.isfinite(v) for v in losses)
    assert losses[-1] < 0.5 * losses[0], losses


def test_misuse_gives_one_clear_error():
    net = _net().eval()
    tri = _encode(net)
    plain = tri.detach().clone()  # no image tokens attached
    with pytest.raises(ValueError, match="image tokens"):
        net.renderer(net.conditioned_field(tri), plain, _ring(1, 16))
    # the NeRF field's heads are not Gaussians, and the NeRF renderer cannot use the Gaussian head
    with pytest.raises(ValueError, match="gaussian_mlp has no"):
        net.field(tri, torch.zeros(1, 4, 3), heads=["density"], point_features=torch.zeros(1, 4, 19))
    from moremouse.errors import ConfigError
    with pytest.raises(ConfigError, match="background"):
        _net(renderer={"splatter": {"name": "gaussians", "background": [1.0, 1.0, 1.0]}})
    with pytest.raises(ConfigError, match="point_decoder: unknown option num_point;"):
        _net(renderer={"point_decoder": {"num_point": 8}})
    with pytest.raises(ConfigError, match="unknown option"):
        _net(renderer={"splatter": {"name": "gaussians", "tilesize": 8}})


def _compose(overrides):
    from hydra import compose, initialize_config_module

    with initialize_config_module(config_module="moremouse.configs", version_base="1.3"):
        cfg = compose(config_name="train", overrides=overrides)
    return cfg


def test_configs_pass_the_schema_checks_and_carry_the_published_sizes():
    from moremouse.utils.config_checks import check_config

    tiny, tuned = _compose(["experiment=triplane_gs_tiny"]), _compose(["experiment=triplane_gs_tuned"])
    for cfg in (tiny, tuned):
        check_config(cfg, ["train"])
        assert cfg.model.renderer.name == "triplane_gaussians" and cfg.model.field.name == "gaussian_mlp"
        assert cfg.stage2.enabled is False
    # the paper's Triplane-GS-Tuned: 200 epochs at lr 1e-6
    assert tuned.trainer.max_epochs == 200 and tuned.optim.lr == 1.0e-6
    m = tuned.model  # Triplane-Gaussian's published sizes
    assert (m.encoder.name, m.encoder.image_size) == ("dinov2", 252)
    assert (m.decoder.plane_size, m.decoder.channels, m.decoder.num_layers, m.decoder.out_channels) == (32, 512, 10, 80)
    pd = m.renderer.point_decoder
    assert (pd.num_points, pd.width, pd.num_layers, list(pd.upsample)) == (2048, 512, 10, [2, 4])
    bad = _compose(["experiment=triplane_gs_tiny", "++model.renderer.num_samples=8"])
    from moremouse.errors import ConfigError
    with pytest.raises(ConfigError, match="num_samples"):
        check_config(bad, ["train"])


def test_tuned_model_builds_at_triplane_gaussian_scale():
    cfg = _compose(["experiment=triplane_gs_tuned", "model.encoder.pretrained=null"])
    torch.manual_seed(0)
    net = MoReMouseNet.from_config(cfg.model)
    assert net.renderer.num_gaussians == 16384
    assert tuple(net.renderer.points.tokens.shape) == (1, 2048, 512) and len(net.renderer.points.blocks) == 10
    assert net.renderer.points.blocks[0].cross_attn.to_k.in_features == 768  # DINOv2-base tokens
    assert net.field.heads["features"].out_features == 6 and net.decoder.resolution == 64


# -- the CLI: a tiny run, then its checkpoint as an evaluation method ------------------------

SMOKE = ["data.generation.num_frames=12", "data.generation.resolution=32", "data.generation.scenes_per_shard=2",
         "data.generation.train.max_frames=2", "data.generation.train.sets_per_frame=1",
         "data.generation.train.views_per_scene=4", "data.generation.eval.max_frames=2", "model.patch_size=12",
         "model.render_resolution=16", "eval.hull_resolution=24", "eval.preview_scenes=1",
         "data.loader.val_scenes=1", "data.loader.num_workers=0", "trainer.val_check_interval=2",
         "trainer.enable_progress_bar=false"]


@pytest.mark.slow
def test_cli_tiny_run_and_its_checkpoint_as_the_moremouse_method(tmp_path, shared_cache):
    run = tmp_path / "run"
    env = dict(os.environ, MOREMOUSE_CACHE=str(shared_cache), OMP_NUM_THREADS="1")
    r = subprocess.run([sys.executable, "-m", "moremouse.cli.train", "experiment=triplane_gs_tiny",
                        "trainer.max_steps=2", f"hydra.run.dir={run}", *SMOKE], capture_output=True, text=True,
                       env=env, cwd=tmp_path, timeout=900)
    assert r.returncode == 0, (r.stdout[-3000:], r.stderr[-3000:])
    ckpt = torch.load(run / "checkpoints" / "last.ckpt", weights_only=True)
    assert ckpt["global_step"] == 2 and ckpt["hyper_parameters"]["model"]["renderer"]["name"] == "triplane_gaussians"
    assert not (run / "stage2").exists()  # one stage
    results = json.loads((run / "eval" / "all_methods.json").read_text())
    assert {"moremouse", "template"} <= set(results) and results["moremouse"]["psnr"] > 0
    from moremouse.registry import build

    method = build("baseline", "moremouse", ckpt_path=str(run / "checkpoints" / "last.ckpt"),
                   label="Triplane-GS (tiny)")
    assert method.label == "Triplane-GS (tiny)"
    cams, cam = _ring(2, 20), _ring(1, 64)
    pred = method.predict(torch.rand(64, 64, 3), torch.ones(64, 64, 1), cams, cam)
    assert tuple(pred["rgb"].shape) == (2, 20, 20, 3) and tuple(pred["mask"].shape) == (2, 20, 20, 1)
    assert tuple(pred["embedding"].shape) == (2, 20, 20, 3)
    assert 0 <= float(pred["mask"].min()) and float(pred["mask"].max()) <= 1
