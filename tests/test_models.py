"""Triplane LRM components: shapes, trunc_exp, ray geometry, analytic volume rendering, chunking."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
import torch
from omegaconf import OmegaConf
from torch import nn

from moremouse.cameras import Cameras, look_at, sphere_rig
from moremouse.models import (Dinov2Encoder, MoReMouseNet, MultiHeadMLPField, NeRFRenderer, TriplaneTransformer,
                              composite_weights, pixel_centers, ray_sphere_intersect,
                              sample_along_rays, sample_triplanes, trunc_exp)
from moremouse.models.activations import TRUNC_EXP_MAX
from moremouse.registry import build

CONFIGS = Path(__file__).resolve().parents[1] / "src" / "moremouse" / "configs" / "model"


def one_camera(distance: float = 2.22, res: int = 16, fov_deg: float = 40.0) -> Cameras:
    center = torch.tensor([[0.0, -distance, 0.0]])
    R, t = look_at(center)
    f = 0.5 * res / math.tan(math.radians(fov_deg) / 2)
    K = torch.tensor([[[f, 0, res / 2], [0, f, res / 2], [0, 0, 1]]])
    return Cameras(K, R, t, res, res)


def small_field(e: int = 3, aggregate: str = "concat") -> MultiHeadMLPField:
    return MultiHeadMLPField(in_channels=8, width=16, trunk_layers=2, embedding_channels=e, aggregate=aggregate)


# -- activations and ray geometry ------------------------------------------------------------------
def test_trunc_exp_value_and_clamped_gradient():
    x = torch.tensor([-3.0, 0.0, 1.0, 20.0, 40.0], requires_grad=True)
    y = trunc_exp(x)
    assert torch.allclose(y, torch.exp(x.detach()))
    y.sum().backward()
    expect = torch.exp(x.detach().clamp(max=TRUNC_EXP_MAX))
    assert torch.allclose(x.grad, expect)
    assert x.grad[-1] == x.grad[-2]  # gradient stops growing above the clamp
    assert torch.isfinite(x.grad).all()


def test_ray_sphere_intersection():
    o = torch.tensor([[0.0, 0.0, -3.0], [0.6, 0.0, -3.0], [2.0, 0.0, -3.0], [0.0, 0.0, 0.5], [0.0, 0.0, 3.0]])
    d = torch.tensor([[0.0, 0.0, 1.0], [0.0, 0.0, 1.0], [0.0, 0.0, 1.0], [0.0, 0.0, 1.0], [0.0, 0.0, 1.0]])
    near, far, hit = ray_sphere_intersect(o, d, 1.0)
    assert hit.tolist() == [True, True, False, True, False]  # last: sphere behind the origin
    assert torch.allclose(near[:2], torch.tensor([2.0, 3.0 - 0.8]))
    assert torch.allclose(far[:2], torch.tensor([4.0, 3.0 + 0.8]))
    assert near[3] == 0 and torch.isclose(far[3], torch.tensor(0.5))  # starts inside
    assert near[2] == far[2] == 0
    # t is in units of |d|: doubling d halves t, and the entry point stays on the sphere
    n2, f2, _ = ray_sphere_intersect(o[:2], 2 * d[:2], 1.0)
    assert torch.allclose(n2, near[:2] / 2) and torch.allclose(f2, far[:2] / 2)
    p = o[:2] + near[:2, None] * d[:2]
    assert torch.allclose(p.norm(dim=-1), torch.ones(2))


def test_sampling_midpoints_and_stratified_bins():
    near, far = torch.tensor([1.0, 2.0]), torch.tensor([3.0, 2.5])
    t, delta = sample_along_rays(near, far, 4, stratified=False)
    assert torch.allclose(t[0], torch.tensor([1.25, 1.75, 2.25, 2.75]))
    assert torch.allclose(delta.sum(-1), far - near)
    ts, _ = sample_along_rays(near, far, 4, stratified=True)
    edges = near[:, None] + (far - near)[:, None] * torch.arange(5) / 4
    assert ((ts >= edges[:, :-1]) & (ts <= edges[:, 1:])).all()
    assert not torch.allclose(ts, t)


def test_composite_weights_constant_density():
    sigma, delta = torch.full((1, 50), 3.0), torch.full((1, 50), 0.02)
    w = composite_weights(sigma, delta)
    assert torch.isclose(w.sum(), torch.tensor(1 - math.exp(-3.0)), atol=1e-6)
    assert (w[0, 1:] < w[0, :-1]).all()  # transmittance decays


# -- components ------------------------------------------------------------------------------------
def test_vit_tiny_tokens_and_layouts():
    enc = build("encoder", "vit_tiny", image_size=32, patch_size=8, dim=32, depth=1, heads=4)
    img = torch.rand(2, 48, 40, 3)
    tok = enc(img)
    assert tok.shape == (2, 1 + 16, 32)
    assert torch.allclose(enc(img.permute(0, 3, 1, 2)), tok, atol=1e-6)  # channel-first gives the same
    with pytest.raises(ValueError, match="3 colour channels"):
        enc(torch.rand(1, 4, 8, 8))


def test_dinov2_random_init_shape_and_freeze():
    enc = Dinov2Encoder(pretrained=None, image_size=28, freeze=True,
                        config=dict(hidden_size=32, num_hidden_layers=1, num_attention_heads=2))
    assert enc.out_dim == 32
    assert not any(p.requires_grad for p in enc.parameters())
    enc.train()
    assert not enc.model.training  # frozen encoder stays in eval mode
    assert enc(torch.rand(2, 50, 50, 3)).shape == (2, 1 + 4, 32)


def test_dinov2_missing_weights_clear_error(tmp_path):
    with pytest.raises(FileNotFoundError, match="huggingface-cli download .*pretrained"):
        Dinov2Encoder(pretrained="moremouse-test/no-such-dinov2", local_files_only=True)
    with pytest.raises(FileNotFoundError, match="config.json"):
        Dinov2Encoder(pretrained=str(tmp_path))


def test_triplane_decoder_shape_and_grad():
    dec = TriplaneTransformer(cross_attention_dim=24, plane_size=4, channels=16, num_layers=2, num_heads=2,
                              head_dim=8, out_channels=6, upsample=2, gradient_checkpointing=True)
    ctx = torch.randn(2, 5, 24, requires_grad=True)
    tri = dec(ctx)
    assert tri.shape == (2, 3, 6, 8, 8)
    tri.square().mean().backward()
    assert dec.tokens.grad is not None and ctx.grad.abs().sum() > 0


def test_sample_triplanes_axes_and_aggregation():
    tri = torch.zeros(1, 3, 1, 2, 2)
    tri[0, 0, 0, 0, 1] = 1.0  # xy plane, row 0 (y < 0), column 1 (x > 0)
    tri[0, 2, 0, 1, 0] = 2.0  # yz plane, row 1 (z > 0), column 0 (y < 0)
    pts = torch.tensor([[[0.5, -0.5, 0.5], [-0.5, 0.5, -0.5]]])  # texel centres at ±radius/2
    f = sample_triplanes(tri, pts, radius=1.0)
    assert torch.allclose(f, torch.tensor([[[1.0, 0.0, 2.0], [0.0, 0.0, 0.0]]]))
    assert torch.allclose(sample_triplanes(tri, pts, radius=1.0, aggregate="sum"), f.sum(-1, keepdim=True))


@pytest.mark.parametrize("e,aggregate", [(3, "concat"), (0, "sum")])
def test_field_heads(e, aggregate):
    fld = small_field(e, aggregate)
    out = fld(torch.randn(2, 3, 8, 6, 6), torch.rand(2, 10, 3) - 0.5)
    assert out["density"].shape == (2, 10, 1)
    assert out["features"].shape == (2, 10, 3 + e) and 0 <= out["features"].min() <= out["features"].max() <= 1
    assert out["deformation"].abs().max() <= fld.deformation_scale
    assert list(fld(torch.randn(1, 3, 8, 6, 6), torch.zeros(1, 1, 3), heads=["density"])) == ["density"]


# -- rendering -------------------------------------------------------------------------------------
class BallField(nn.Module):
    """Analytic field: raw density ``sigma`` inside |p| < rho (or k·(rho - |p|) when smooth)."""

    def __init__(self, sigma: float, rho: float, color=(0.2, 0.4, 0.6), smooth: bool = False):
        super().__init__()
        self.sigma, self.rho, self.smooth = sigma, rho, smooth
        self.color = torch.tensor(color)
        self.embedding_channels = 0

    def forward(self, triplanes, points, heads=None):
        r = points.norm(dim=-1, keepdim=True)
        dens = self.sigma * (self.rho - r) if self.smooth else self.sigma * (r < self.rho).float()
        return {"density": dens, "features": self.color.expand(*points.shape[:-1], 3)}


def test_constant_density_ball_closed_form():
    sigma, rho = 2.0, 0.6
    cams = one_camera(res=16)
    rnd = NeRFRenderer(radius=0.87, num_samples=512, density_bias=0.0, density_activation="relu",
                       background="white").eval()
    out = rnd(BallField(sigma, rho), torch.zeros(1, 3, 1, 2, 2), cams)
    o, d = cams.pixel_rays()
    b = torch.linalg.cross(o[0], d[0]).norm(dim=-1)  # distance of each ray from the ball centre
    chord = 2 * torch.sqrt((rho ** 2 - b ** 2).clamp_min(0))
    e = torch.exp(-sigma * chord)
    t0 = (-(o[0] * d[0]).sum(-1) - chord / 2)
    dist = t0 * (1 - e) + 1 / sigma - e * (chord + 1 / sigma)  # ∫ t σ exp(-σ(t - t0)) dt over the chord
    z = dist * (d[0] @ cams.R[0, 2])
    assert (chord > 0).any() and (chord == 0).any()
    opacity = out["opacity"].view(-1)
    assert torch.allclose(opacity, 1 - e, atol=0.01)
    assert torch.allclose(out["distance"].view(-1), dist, atol=0.01)
    assert torch.allclose(out["depth"].view(-1), z, atol=0.01)
    rgb = out["rgb"].view(-1, 3)
    assert torch.allclose(rgb, opacity[:, None] * torch.tensor([0.2, 0.4, 0.6]) + (1 - opacity[:, None]), atol=1e-5)
    assert "embedding" not in out and "normal" not in out


def test_normals_point_outwards():
    cams = one_camera(res=8, fov_deg=20.0)
    rnd = NeRFRenderer(num_samples=256, density_bias=0.0, density_activation="relu").eval()
    with torch.no_grad():
        out = rnd(BallField(2000.0, 0.5, smooth=True), torch.zeros(1, 3, 1, 2, 2), cams, normals=True)
    o, d = cams.pixel_rays()
    near, _, hit = ray_sphere_intersect(o[0], d[0], 0.5)
    surf = o[0] + near[:, None] * d[0]
    n = out["normal"].view(-1, 3)
    assert hit.all()
    cos = torch.nn.functional.cosine_similarity(n, surf / surf.norm(dim=-1, keepdim=True), dim=-1)
    assert (cos > 0.98).all()


def test_chunked_equals_unchunked_and_pixel_subset():
    torch.manual_seed(0)
    fld, tri = small_field(), torch.randn(1, 3, 8, 6, 6)
    cams = sphere_rig(2, resolution=8)
    full = NeRFRenderer(num_samples=16, chunk_size=100000).eval()
    small = NeRFRenderer(num_samples=16, chunk_size=7).eval()
    a, b = full(fld, tri, cams), small(fld, tri, cams)
    assert a["rgb"].shape == (1, 2, 8, 8, 3) and a["embedding"].shape == (1, 2, 8, 8, 3)
    for k in a:
        assert torch.allclose(a[k], b[k], atol=1e-6), k
    idx = torch.tensor([[0, 53, 7], [63, 2, 40]])  # (V, R) flat pixel indices
    pix = pixel_centers(idx, 8)
    assert torch.equal(pix[0, 1], torch.tensor([5.5, 6.5]))  # 53 = row 6, column 5
    sub = full(fld, tri, cams, pixels=pix)
    assert sub["rgb"].shape == (1, 2, 3, 3)
    for k in ("rgb", "depth", "embedding"):
        gathered = torch.stack([a[k][0, v].reshape(64, -1)[idx[v]] for v in range(2)])
        assert torch.allclose(sub[k][0], gathered, atol=1e-6), k


def test_stratified_in_training_only():
    torch.manual_seed(0)
    fld, tri, cams = small_field(), torch.randn(1, 3, 8, 6, 6), sphere_rig(1, resolution=4)
    rnd = NeRFRenderer(num_samples=8)
    a, b = rnd(fld, tri, cams)["rgb"], rnd(fld, tri, cams)["rgb"]
    assert not torch.allclose(a, b)
    rnd.eval()
    assert torch.equal(rnd(fld, tri, cams)["rgb"], rnd(fld, tri, cams)["rgb"])


def test_background_choices_and_errors():
    tri, cams = torch.zeros(1, 3, 1, 2, 2), one_camera(res=4)
    empty = BallField(0.0, 0.1)
    kw = dict(num_samples=4, density_activation="relu", density_bias=0.0)
    black = NeRFRenderer(background="black", **kw).eval()(empty, tri, cams)
    assert black["rgb"].abs().max() == 0
    col = NeRFRenderer(background=[0.1, 0.2, 0.3], **kw).eval()(empty, tri, cams)
    assert torch.allclose(col["rgb"][0, 0, 0, 0], torch.tensor([0.1, 0.2, 0.3]))
    with pytest.raises(ValueError, match="background"):
        NeRFRenderer(background="pink")
    with pytest.raises(ValueError, match="pixels"):
        NeRFRenderer(**kw)(empty, tri, cams, pixels=torch.zeros(2, 3, 2))


# -- the assembled network (tiny config) -----------------------------------------------------------
def test_tiny_config_train_step_and_no_embedding():
    cfg = OmegaConf.load(CONFIGS / "tiny.yaml")
    net = MoReMouseNet.from_config(cfg)
    counts = net.num_parameters()
    assert counts["total"] == sum(p.numel() for p in net.parameters()) and counts["renderer"] == 0
    assert cfg.lift == "pixel_aligned"  # the CPU deviation: the network is given its input camera
    cams = sphere_rig(2, resolution=16)
    inp = sphere_rig(1, resolution=80)
    with pytest.raises(ValueError, match="input camera"):
        net(torch.rand(1, 80, 80, 3), [cams])
    out = net(torch.rand(1, 80, 80, 3), [cams], input_K=inp.K, input_t=inp.t, input_R=inp.R)
    assert out["triplanes"].shape == (1, 3, 16, 64, 64)
    assert out["rgb"].shape == (1, 2, 16, 16, 3) and out["embedding"].shape == (1, 2, 16, 16, 3)
    (out["rgb"].mean() + out["embedding"].mean() + out["opacity"].mean()).backward()
    assert net.decoder.tokens.grad.abs().sum() > 0 and net.encoder.patch.weight.grad.abs().sum() > 0

    cfg.field.embedding_channels = 0
    net0 = MoReMouseNet.from_config(cfg).eval()
    with torch.no_grad():
        inp = sphere_rig(1, resolution=64)
        out0 = net0(torch.rand(1, 64, 64, 3), cams, pixels=torch.rand(2, 5, 2) * 16, input_K=inp.K, input_t=inp.t,
                    input_R=inp.R)
    assert "embedding" not in out0 and out0["rgb"].shape == (1, 2, 5, 3)
    with pytest.raises(ValueError, match="unknown keys"):
        MoReMouseNet.from_config({**OmegaConf.to_container(cfg), "bogus": 1})


def test_input_view_frame_renders_relative_to_the_input_camera():
    from scipy.spatial.transform import Rotation

    cfg = {**OmegaConf.to_container(OmegaConf.load(CONFIGS / "tiny.yaml")), "lift": "none"}
    assert cfg["frame"] == "world"  # the default (ours: the paper does not say which frame it uses)
    net = MoReMouseNet.from_config({**cfg, "frame": "input_view"}).eval()
    cams = sphere_rig(6, resolution=12)
    with torch.no_grad():
        tri = net.encode(torch.rand(2, 64, 64, 3))
        # the input camera sees the triplanes from the canonical pose whatever its world pose
        a = net.render_world(tri, [cams[:1], cams[1:2]], cams.R[:2])
        canon = cams[:1].rotate_world(cams.R[0])
        b = net.render(tri, canon)
        assert torch.allclose(a["rgb"], b["rgb"], atol=1e-5)
        # rotating the world and every camera together changes nothing
        Q = torch.tensor(Rotation.random(random_state=3).as_matrix(), dtype=torch.float32)
        c = net.render_world(tri, cams[2:5], cams.R[:2])
        d = net.render_world(tri, cams[2:5].rotate_world(Q), cams.R[:2] @ Q.T)
        for k in c:
            assert torch.allclose(c[k], d[k], atol=1e-4), k
    # normals come back in world coordinates: they rotate with the world
    n1 = net.render_world(tri, cams[2:3], cams.R[:2], normals=True)["normal"]
    n2 = net.render_world(tri, cams[2:3].rotate_world(Q), cams.R[:2] @ Q.T, normals=True)["normal"]
    # (normals are density gradients: bilinear triplane lookups make them jump at texel edges, so
    # a rounding-level shift of a sample can flip a rare pixel; the rest must agree tightly)
    err = (n2 - n1 @ Q.T).abs().amax(-1)
    assert err.median() < 1e-5 and (err > 1e-4).float().mean() < 0.02, (err.median(), err.max())
    with pytest.raises(ValueError, match="input camera"):
        net.render_world(tri, cams[2:3])
    world = MoReMouseNet.from_config(cfg).eval()
    with torch.no_grad():
        tri_w = world.encode(torch.rand(1, 64, 64, 3))
        assert torch.equal(world.render_world(tri_w, cams[:2], cams.R[3])["rgb"], world.render(tri_w, cams[:2])["rgb"])
    with pytest.raises(ValueError, match="model.frame"):
        MoReMouseNet.from_config({**cfg, "frame": "camera"})


def test_input_camera_token_conditions_on_the_preprocessing_zoom():
    cfg = {**OmegaConf.to_container(OmegaConf.load(CONFIGS / "tiny.yaml")), "lift": "none"}
    net = MoReMouseNet.from_config({**cfg, "input_camera": "intrinsics"}).eval()
    assert net.num_parameters()["camera_token"] > 0
    img = torch.rand(1, 64, 64, 3)
    K = torch.tensor([[[80.0, 0, 32], [0, 80.0, 32], [0, 0, 1]]])
    with torch.no_grad():
        a = net.encode(img, K)
        b = net.encode(img, K * torch.tensor([[2.0], [2.0], [1.0]]))
        # the same image at twice the resolution with the same normalised intrinsics: same token
        t64 = net.camera_token(K, 64, 64)
        t128 = net.camera_token(K * torch.tensor([[2.0], [2.0], [1.0]]), 128, 128)
    assert not torch.allclose(a, b)  # the zoom changes the reconstruction
    assert torch.allclose(t64, t128, atol=1e-6)
    with pytest.raises(ValueError, match="input_K_pre"):
        net.encode(img)
    with pytest.raises(ValueError, match="input_camera"):
        MoReMouseNet.from_config({**cfg, "input_camera": "pose"})


def test_field_color_channels_give_colour_its_own_branch():
    """With color_channels the features head reads only the last k triplane channels (through its
    own trunk) and the density head only the others."""
    from moremouse.models.field import MultiHeadMLPField

    torch.manual_seed(0)
    f = MultiHeadMLPField(8, width=16, trunk_layers=2, head_layers=1, color_channels=3)
    tri = torch.randn(1, 3, 8, 16, 16, requires_grad=True)
    pts = torch.rand(1, 50, 3) - 0.5
    out = f(tri, pts, heads=["density", "features"])
    assert out["density"].shape == (1, 50, 1) and out["features"].shape == (1, 50, 6)
    g_color = torch.autograd.grad(out["features"].sum(), tri, retain_graph=True)[0]
    g_density = torch.autograd.grad(out["density"].sum(), tri)[0]
    assert g_color[:, :, :5].abs().sum() == 0 and g_color[:, :, 5:].abs().sum() > 0
    assert g_density[:, :, 5:].abs().sum() == 0 and g_density[:, :, :5].abs().sum() > 0
    with torch.no_grad():  # the in-place / blocked no-grad path gives the same values
        again = f(tri, pts, heads=["density", "features"])
    assert torch.allclose(again["features"], out["features"]) and torch.allclose(again["density"], out["density"])
    with pytest.raises(ValueError, match="color_channels"):
        MultiHeadMLPField(8, color_channels=8)
