"""model=triposr: the official TripoSR key set maps onto the paper-size network (meta device); on
the tiny twin a random state dict with the official names, once mapped and loaded, computes what
an independent re-implementation of TripoSR's forward (written here from its formulas) computes;
experiment=triposr_tuned composes at paper shapes; triposr_tuned_tiny trains and evaluates."""

import math
import os
import subprocess
import sys

import pytest
import torch
import torch.nn.functional as F
from hydra import compose, initialize_config_module
from omegaconf import OmegaConf

from moremouse.cameras import Cameras
from moremouse.errors import InputNotFoundError
from moremouse.models import MoReMouseNet
from moremouse.models.triposr_weights import (TRIPOSR_CONFIG, load_triposr_checkpoint, map_triposr_state_dict,
                                              official_key_shapes)
from moremouse.utils.checkpoint import CheckpointError

#: the official-tree description of configs/model/triposr_tiny.yaml
TINY = dict(vit_hidden=64, vit_layers=2, vit_intermediate=128, vit_patch=8, vit_image_size=32, plane_size=16,
            num_channels=64, num_layers=2, num_heads=4, head_dim=16, cross_attention_dim=64, post_out_channels=16,
            upsample=2, mlp_in_channels=48, n_neurons=32, n_hidden_layers=9)


def _model_cfg(name, *overrides):
    with initialize_config_module(config_module="moremouse.configs", version_base="1.3"):
        cfg = compose(config_name="train", overrides=[f"model={name}", *overrides])
    return OmegaConf.to_container(cfg.model, resolve=True)


def _random_official(cfg, seed=0):
    g = torch.Generator().manual_seed(seed)
    out = {}
    for k, shape in official_key_shapes(cfg).items():
        t = torch.randn(shape, generator=g) * (shape[1] ** -0.5 if len(shape) > 1 else 0.1)  # ~unit activations
        if "norm" in k and k.endswith("weight"):
            t = 1.0 + t
        if k.startswith("decoder.layers.") and len(shape) > 1:
            t = t * (0.3 if shape[0] == 4 else 1.6)  # a spatially varying field through 9 SiLU layers
        out[k] = t
    return out


@pytest.mark.slow
def test_official_key_set_fits_paper_size_model_on_meta():
    """Every official key (TripoSR config.yaml shapes, ~420M parameters) lands on a parameter of
    the paper-size model=triposr with the right shape, and every parameter gets one."""
    with torch.device("meta"):
        net = MoReMouseNet.from_config(_model_cfg("triposr"))
    shapes = official_key_shapes()
    assert sum(math.prod(s) for s in shapes.values()) == pytest.approx(419.3e6, rel=1e-3)
    assert shapes["tokenizer.embeddings"] == (3, 1024, 32, 32)
    assert shapes["post_processor.upsample.weight"] == (1024, 40, 2, 2)
    assert shapes["decoder.layers.0.weight"] == (64, 120) and shapes["decoder.layers.18.weight"] == (4, 64)
    assert len([k for k in shapes if k.startswith("backbone.transformer_blocks.") and k.endswith("norm1.weight")]) == 16
    target = net.state_dict()
    mapped = map_triposr_state_dict({k: torch.empty(s, device="meta") for k, s in shapes.items()}, target)
    assert set(mapped) == set(target)
    assert all(tuple(mapped[k].shape) == tuple(v.shape) for k, v in target.items())
    assert len(mapped) == len(shapes) - 2 + 2  # pooler weight + bias dropped; the MLP output layer split in two
    assert net.num_parameters()["total"] == pytest.approx(418.7e6, rel=1e-3)


def test_strict_mapping_lists_unknown_and_missing_keys():
    net = MoReMouseNet.from_config(_model_cfg("triposr_tiny"))
    official = _random_official(TINY)
    official["backbone.extra.weight"] = torch.zeros(1)
    del official["backbone.proj_out.bias"]
    with pytest.raises(CheckpointError) as err:
        map_triposr_state_dict(official, net.state_dict(), source="ckpt")
    msg = str(err.value)
    assert "\n" not in msg and "backbone.extra.weight" in msg and "decoder.proj_out.bias" in msg
    wrong = _random_official({**TINY, "n_neurons": 16})
    with pytest.raises(CheckpointError, match="shape mismatch"):
        map_triposr_state_dict(wrong, net.state_dict())


def test_component_options_are_checked():
    """Misspelt options of the TripoSR components are refused by the config checks (their schemas are
    their constructors' arguments)."""
    from moremouse.registry import unknown_options

    assert unknown_options("volume_renderer", "triposr_nerf", {"radius", "bounds", "occupancy", "typo"})[0] == ["typo"]
    assert unknown_options("triplane_decoder", "triposr", {"plane_size", "norm_groups", "typo"})[0] == ["typo"]
    assert unknown_options("encoder", "dino_vit", {"pos_interpolation", "typo"})[0] == ["typo"]


def test_missing_weights_one_clear_error(tmp_path):
    with pytest.raises(InputNotFoundError, match="huggingface-cli download stabilityai/TripoSR --local-dir DIR"):
        load_triposr_checkpoint(tmp_path)
    with pytest.raises(InputNotFoundError, match="model.pretrained_triposr"):
        MoReMouseNet.from_config(_model_cfg("triposr_tiny"), pretrained_triposr=str(tmp_path / "nope"))
    from moremouse.baselines.contract_check import check_missing_weights

    check_missing_weights(lambda: MoReMouseNet.from_config(_model_cfg("triposr_tiny"), pretrained_triposr=str(tmp_path)),
                          mentions=[str(tmp_path), "download"])


# -- an independent TripoSR forward (tsr/models/*: Transformer1D, TriplaneUpsampleNetwork, NeRFMLP,
# -- TriplaneNeRFRenderer) over the official-named tensors ----------------------------------------

def _attention(x, ctx, sd, pre, heads):
    q, k, v = (F.linear(t, sd[pre + n]) for t, n in ((x, "to_q.weight"), (ctx, "to_k.weight"), (ctx, "to_v.weight")))
    b, lq, d = q.shape
    split = lambda t: t.view(b, t.shape[1], heads, d // heads).transpose(1, 2)
    q, k, v = split(q), split(k), split(v)
    w = torch.softmax(q @ k.transpose(-1, -2) / math.sqrt(d // heads), -1)
    out = (w @ v).transpose(1, 2).reshape(b, lq, d)
    return F.linear(out, sd[pre + "to_out.0.weight"], sd[pre + "to_out.0.bias"])


def _ln(x, sd, pre):
    return F.layer_norm(x, x.shape[-1:], sd[pre + ".weight"], sd[pre + ".bias"], eps=1e-5)


def reference_scene_codes(sd, image_tokens, c):
    """TSR.forward after the image tokenizer: (B, Nt, 768-ish) -> (B, 3, C_out, 2P, 2P)."""
    b, p, ch = image_tokens.shape[0], c["plane_size"], c["num_channels"]
    x = sd["tokenizer.embeddings"].unsqueeze(0).expand(b, -1, -1, -1, -1)        # B Np Ct Hp Wp
    x = x.permute(0, 2, 1, 3, 4).reshape(b, ch, 3 * p * p)                        # B Ct (Np Hp Wp)
    h = F.group_norm(x, 32, sd["backbone.norm.weight"], sd["backbone.norm.bias"], eps=1e-6)
    h = F.linear(h.permute(0, 2, 1), sd["backbone.proj_in.weight"], sd["backbone.proj_in.bias"])
    for i in range(c["num_layers"]):
        pre = f"backbone.transformer_blocks.{i}."
        n = _ln(h, sd, pre + "norm1")
        h = h + _attention(n, n, sd, pre + "attn1.", c["num_heads"])
        h = h + _attention(_ln(h, sd, pre + "norm2"), image_tokens, sd, pre + "attn2.", c["num_heads"])
        val, gate = F.linear(_ln(h, sd, pre + "norm3"), sd[pre + "ff.net.0.proj.weight"],
                             sd[pre + "ff.net.0.proj.bias"]).chunk(2, -1)
        h = h + F.linear(val * F.gelu(gate), sd[pre + "ff.net.2.weight"], sd[pre + "ff.net.2.bias"])
    h = F.linear(h, sd["backbone.proj_out.weight"], sd["backbone.proj_out.bias"]).permute(0, 2, 1) + x
    planes = h.reshape(b, ch, 3, p, p).permute(0, 2, 1, 3, 4).reshape(b * 3, ch, p, p)
    up = F.conv_transpose2d(planes, sd["post_processor.upsample.weight"], sd["post_processor.upsample.bias"], stride=2)
    return up.reshape(b, 3, -1, 2 * p, 2 * p)


def reference_query(sd, triplane, pos, radius, n_hidden):
    """TriplaneNeRFRenderer.query_triplane + NeRFMLP: triplane (3,C,H,W), pos (N,3) -> σ (N,), rgb (N,3)."""
    x = pos / radius
    idx = torch.stack([x[:, [0, 1]], x[:, [0, 2]], x[:, [1, 2]]], 0)                 # (3, N, 2)
    f = F.grid_sample(triplane, idx[:, None], align_corners=False, mode="bilinear")  # (3, C, 1, N)
    h = f[:, :, 0].permute(2, 0, 1).reshape(pos.shape[0], -1)                       # N (Np Cp)
    for j in range(n_hidden):
        h = F.silu(F.linear(h, sd[f"decoder.layers.{2 * j}.weight"], sd[f"decoder.layers.{2 * j}.bias"]))
    out = F.linear(h, sd[f"decoder.layers.{2 * n_hidden}.weight"], sd[f"decoder.layers.{2 * n_hidden}.bias"])
    return torch.exp(out[:, 0] - 1.0), torch.sigmoid(out[:, 1:4])


def reference_render(sd, triplane, rays_o, rays_d, radius, n_samples, n_hidden):
    """TriplaneNeRFRenderer._forward: rays (R,3) -> rgb (R,3) over white."""
    r = radius * (1 - 1e-3)
    d = torch.where(rays_d.abs() < 1e-6, torch.full_like(rays_d, 1e-6), rays_d)
    i0, i1 = (r - rays_o) / d, (-r - rays_o) / d
    near = torch.minimum(i0, i1).amax(-1).clamp_min(0)
    far = torch.maximum(i0, i1).amin(-1)
    valid = far - near > 0.01
    tv = torch.linspace(0, 1, n_samples + 1)
    mid = (tv[:-1] + tv[1:]) / 2
    z = near[valid, None] * (1 - mid) + far[valid, None] * mid
    xyz = rays_o[valid, None] + z[..., None] * rays_d[valid, None]
    sigma, rgb = reference_query(sd, triplane, xyz.reshape(-1, 3), radius, n_hidden)
    alpha = 1 - torch.exp(-(tv[1:] - tv[:-1]) * sigma.view(z.shape))
    trans = torch.cat([torch.ones_like(alpha[:, :1]), torch.cumprod(1 - alpha[:, :-1] + 1e-10, -1)], -1)
    w = alpha * trans
    out = torch.zeros(rays_o.shape[0], 3)
    opacity = torch.zeros(rays_o.shape[0])
    out[valid] = (w[..., None] * rgb.view(*z.shape, 3)).sum(1)
    opacity[valid] = w.sum(1)
    return out + (1 - opacity[:, None])


def triposr_rays(azimuth_deg, distance, fovy_deg, size):
    """get_spherical_cameras at elevation 0 (TripoSR's frame: x back, y right, z up) -> (H·W, 3) each."""
    a = math.radians(azimuth_deg)
    pos = torch.tensor([distance * math.cos(a), distance * math.sin(a), 0.0])
    look = -pos / pos.norm()
    right = F.normalize(torch.linalg.cross(look, torch.tensor([0.0, 0.0, 1.0])), dim=0)
    up = torch.linalg.cross(right, look)
    f = 0.5 * size / math.tan(math.radians(fovy_deg) / 2)
    j, i = torch.meshgrid(torch.arange(size) + 0.5, torch.arange(size) + 0.5, indexing="ij")
    dirs = torch.stack([(i - size / 2) / f, -(j - size / 2) / f, -torch.ones_like(i)], -1).reshape(-1, 3)
    world = dirs[:, :1] * right + dirs[:, 1:2] * up + dirs[:, 2:] * (-look)
    return pos.expand_as(world), F.normalize(world, dim=-1)


def test_tiny_twin_computes_triposr_forward(tmp_path):
    """Official-named random weights -> model.pretrained_triposr -> the same triplanes and renders as
    the reference TripoSR forward, in TripoSR's camera convention (input view = azimuth 0)."""
    official = _random_official(TINY, seed=3)
    official["decoder.layers.18.bias"][0] += 2.0  # denser: partly opaque renders
    torch.save(official, tmp_path / "model.ckpt")
    net = MoReMouseNet.from_config(_model_cfg("triposr_tiny", "model.renderer.occupancy=false"),
                                   pretrained_triposr=str(tmp_path)).eval()
    own = dict(net.named_parameters())
    assert own["decoder.tokens"].shape == (1, 3 * 16 * 16, 64)
    assert torch.equal(own["field.heads.density.0.weight"], official["decoder.layers.18.weight"][:1])
    assert torch.equal(own["decoder.upsampler.weight"], official["post_processor.upsample.weight"])
    images = torch.rand(2, 40, 40, 3, generator=torch.Generator().manual_seed(1))
    with torch.no_grad():
        tokens = net.encoder(images)
        tri = net.encode(images)
        ref = reference_scene_codes(official, tokens, TINY)
    assert tokens.shape == (2, 1 + 8 * 8, 64) and tri.shape == (2, 3, 16, 32, 32)
    assert tri.abs().max() > 0.1 and torch.allclose(tri, ref, atol=1e-5, rtol=1e-4), (tri - ref).abs().max()
    # renders: our input-view camera (R = I) is TripoSR's azimuth 0; azimuth 90 sits on the input image's right
    size, dist, fov = 12, 1.9, 40.0
    f = 0.5 * size / math.tan(math.radians(fov) / 2)
    K = torch.tensor([[f, 0, size / 2], [0, f, size / 2], [0, 0, 1.0]]).expand(2, 3, 3)
    R = torch.stack([torch.eye(3), torch.tensor([[0, 0, 1.0], [0, 1, 0], [-1, 0, 0]])])
    cams = Cameras(K=K.clone(), R=R, t=torch.tensor([[0, 0, dist]] * 2), width=size, height=size)
    with torch.no_grad():
        ours = net.render(tri[:1], cams)["rgb"][0]  # (2, H, W, 3)
    for v, az in enumerate((0.0, 90.0)):
        o, d = triposr_rays(az, dist, fov, size)
        with torch.no_grad():
            want = reference_render(official, tri[0], o, d, 0.87, 32, 9).view(size, size, 3)
        assert torch.allclose(ours[v], want, atol=1e-4), (v, (ours[v] - want).abs().max())
        assert want.std() > 0.02 and want.min() < 0.9  # a non-trivial image
    assert (ours[0] - ours[1]).abs().max() > 0.05


def test_legacy_position_interpolation():
    """pos_interpolation=legacy resamples the 14x14 table to 32x32 as transformers 4.35 (TripoSR's pin):
    bicubic, scale factor 32.1/14; the installed library's size-based resampling differs slightly."""
    from moremouse.models.triposr import DinoViTEncoder

    small = dict(hidden_size=8, num_hidden_layers=1, num_attention_heads=2, intermediate_size=16)
    legacy, new = (DinoViTEncoder(config=small, pos_interpolation=p) for p in ("legacy", "transformers"))
    new.load_state_dict(legacy.state_dict())
    table = legacy.model.embeddings.position_embeddings  # (1, 197, 8)
    tokens = torch.zeros(1, 1 + 32 * 32, 8)
    got = legacy.model.embeddings.interpolate_pos_encoding(tokens, 512, 512)
    grid = table[:, 1:].reshape(1, 14, 14, 8).permute(0, 3, 1, 2)
    want = F.interpolate(grid, scale_factor=(32.1 / 14, 32.1 / 14), mode="bicubic", align_corners=False)
    assert torch.allclose(got[:, 1:], want.permute(0, 2, 3, 1).reshape(1, -1, 8)) and torch.equal(got[:, :1], table[:, :1])
    other = new.model.embeddings.interpolate_pos_encoding(tokens, 512, 512)
    assert other.shape == got.shape and not torch.allclose(other, got, atol=1e-4)
    x = torch.rand(1, 64, 64, 3)
    assert legacy(x).shape == (1, 1 + 32 * 32, 8)  # resized to image_size 512


def test_safetensors_checkpoint_loads(tmp_path):
    from safetensors.torch import save_file

    official = _random_official(TINY, seed=5)
    save_file({k: v.contiguous() for k, v in official.items()}, str(tmp_path / "model.safetensors"))
    net = MoReMouseNet.from_config(_model_cfg("triposr_tiny"), pretrained_triposr=str(tmp_path))
    assert torch.equal(net.field.trunk[0].weight, official["decoder.layers.0.weight"])


def test_paper_size_experiment_composes_and_instantiates():
    """experiment=triposr_tuned passes the CLI's config checks and builds its LightningModule with the
    paper objective (meta device: the 420M-parameter shapes without the memory; as
    test_sweeps.test_paper_system_instantiates_with_paper_shapes does for paper_full)."""
    from moremouse.registry import build
    from moremouse.utils.config_checks import check_config

    with initialize_config_module(config_module="moremouse.configs", version_base="1.3"):
        cfg = compose(config_name="train", overrides=["experiment=triposr_tuned", "loss.terms.lpips.allow_random_trunk=true"])
    cfg.paths.output_dir = "/tmp/moremouse-triposr"
    check_config(cfg, ["train", "data", "eval"])
    with torch.device("meta"):
        system = build("system", cfg.system, model=cfg.model, loss=cfg.loss, optim=cfg.optim)
    assert system.net.num_parameters()["decoder"] == pytest.approx(332.8e6, rel=1e-3)
    assert set(system.criterion.terms) == {"mse", "lpips", "mask_bce", "smooth_l1", "depth"}
    assert "embedding" not in cfg.loss.terms.mse.channels
    assert cfg.optim.lr == 1.0e-6 and cfg.trainer.max_epochs == 120  # paper
    m = cfg.model
    assert (m.encoder.name, m.encoder.image_size, m.decoder.plane_size, m.decoder.channels) == ("dino_vit", 512, 32, 1024)
    assert (m.decoder.num_layers, m.decoder.num_heads, m.decoder.head_dim, m.decoder.out_channels) == (16, 16, 64, 40)
    assert (m.field.width, m.field.trunk_layers, m.renderer.num_samples, m.renderer.radius) == (64, 9, 128, 0.87)
    assert m.renderer.density_bias == -1.0 and m.field.aggregate == "concat" and not cfg.stage2.enabled
    assert TRIPOSR_CONFIG["n_hidden_layers"] == m.field.trunk_layers


@pytest.mark.slow
def test_tiny_tuned_trains_and_loads_as_a_method(tmp_path, shared_cache):
    """A few CPU steps of experiment=triposr_tuned_tiny, then the checkpoint through the `moremouse`
    baseline (the evaluation's method entry) and the method contract check."""
    from moremouse.baselines.contract_check import check_method
    from moremouse.registry import build_from_cfg

    run = tmp_path / "run"
    env = dict(os.environ, MOREMOUSE_CACHE=str(shared_cache), OMP_NUM_THREADS="1")
    args = ["experiment=triposr_tuned_tiny", f"hydra.run.dir={run}", "trainer.max_steps=3", "final_eval=false",
            "data.generation.num_frames=12", "data.generation.resolution=32", "data.generation.scenes_per_shard=2",
            "data.generation.train.max_frames=2", "data.generation.train.sets_per_frame=1",
            "data.generation.train.views_per_scene=4", "data.generation.eval.max_frames=2", "data.loader.batch_size=2",
            "data.loader.val_scenes=1", "data.loader.num_workers=0", "model.patch_size=12", "model.render_resolution=16",
            "model.renderer.num_samples=8", "trainer.val_check_interval=3", "checkpoint.every_n_steps=3"]
    r = subprocess.run([sys.executable, "-m", "moremouse.cli.train", *args], capture_output=True, text=True,
                       env=env, cwd=tmp_path, timeout=600)
    assert r.returncode == 0, (r.stdout[-3000:], r.stderr[-3000:])
    ckpt = run / "checkpoints" / "last.ckpt"
    assert ckpt.is_file() and not (run / "stage2").exists()
    method = build_from_cfg("baseline", {"name": "moremouse", "ckpt_path": str(ckpt), "label": "TripoSR-Tuned (tiny)"})
    assert method.label == "TripoSR-Tuned (tiny)" and method.net.frame == "input_view"
    K = torch.tensor([[[30.0, 0, 16], [0, 30.0, 16], [0, 0, 1]]])
    cam = Cameras(K=K, R=torch.eye(3)[None], t=torch.tensor([[0, 0, 2.2]]), width=32, height=32)
    out = method.predict(torch.rand(32, 32, 3), torch.ones(32, 32, 1), cam, cam)
    assert out["rgb"].shape == (1, 32, 32, 3) and out["mask"].shape == (1, 32, 32, 1)
    assert torch.isfinite(out["rgb"]).all()
    check_method(method, name="TripoSR-Tuned (tiny)")
