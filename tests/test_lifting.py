"""Projective lift of patch features onto the triplane (model.lift; not in the paper)."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from omegaconf import OmegaConf
from torch import nn

import moremouse.configs
from moremouse.cameras import Cameras, look_at
from moremouse.cameras.rigs import intrinsics_from_fov
from moremouse.models import MoReMouseNet, sample_triplanes
from moremouse.models.lifting import ProjectiveLift, plane_points, plane_token_centres, project_points, tokens_to_grid

TINY = Path(moremouse.configs.__file__).parent / "model" / "tiny.yaml"


def tiny_cfg(**over):
    cfg = OmegaConf.to_container(OmegaConf.load(TINY))
    cfg.update(over)
    return cfg


def random_camera(seed: int = 0) -> Cameras:
    g = torch.Generator().manual_seed(seed)
    eye = torch.randn(1, 3, generator=g)
    R, t = look_at(2.22 * eye / eye.norm())
    return Cameras(intrinsics_from_fov(29.86, 64, 64, 1), R, t, 64, 64)


def test_project_points_matches_cameras_project():
    cam = random_camera(1)
    pts = torch.rand(1, 50, 3) - 0.5
    uv = project_points(pts, cam.K, cam.R, cam.t)
    ref, _ = cam.project(pts[0])
    assert torch.allclose(uv, ref, atol=1e-4)


def test_plane_points_follow_the_triplane_layout():
    """A triplane whose cells hold their own (a, b) coordinates samples back those coordinates at
    every depth of its cells' lines (the lift and the field agree on plane axes and cell order)."""
    p, r, d = 8, 0.87, 4
    s = plane_token_centres(p, r)
    rows, cols = torch.meshgrid(s, s, indexing="ij")
    tri = torch.stack([torch.stack([cols, rows], 0)] * 3, 0)[None]  # (1, 3, 2, P, P): (col coord, row coord)
    pts = plane_points(p, r, d)  # (3, P², D, 3)
    axes = ((0, 1), (0, 2), (1, 2))
    for k, (a, b) in enumerate(axes):
        q = pts[k].reshape(1, -1, 3)
        got = sample_triplanes(tri, q, r).view(-1, 3, 2)[:, k]
        assert torch.allclose(got, q[0][:, [a, b]], atol=1e-5)
        normal = 3 - a - b
        assert torch.allclose(pts[k][:, :, normal], plane_token_centres(d, r).expand(p * p, d))


def test_lift_reads_the_patches_its_cells_project_to():
    """In the input-view frame (R = I) the centre xy cell lands on the centre patches, and a cell
    whose line misses the hot patch does not see it."""
    lift = ProjectiveLift(context_dim=16, channels=16, plane_size=8, radius=0.87, depth_samples=4)
    lift.norm = nn.Identity()
    for proj in lift.proj:
        nn.init.eye_(proj.weight)
        nn.init.zeros_(proj.bias)
    h = w = 4
    tokens = torch.zeros(1, 1 + h * w, 16)
    hot = 1 + 1 * w + 1  # patch (row 1, col 1): upper left of the centre
    tokens[0, hot, 0] = 1.0
    f = 64 / (2 * torch.tan(torch.deg2rad(torch.tensor(29.86 / 2))))
    K = torch.tensor([[[f, 0, 32.0], [0, f, 32.0], [0, 0, 1]]])
    out = lift(tokens_to_grid(tokens, (h, w)), K, torch.eye(3)[None], torch.tensor([[0, 0, 2.22]]), (64, 64))
    xy = out[0, :64, 0].detach().view(8, 8)  # plane 0 rows = y, cols = x
    assert xy[3, 3] > xy[4, 4] and xy[3, 3] > 0.2
    assert xy[7, 7] == pytest.approx(0.0, abs=1e-6)
    assert out.shape == (1, 3 * 64, 16)


@pytest.mark.parametrize("frame,lift", [("input_view", "project"), ("world", "project_skip"), ("input_view", "project_pixels")])
def test_lifted_model_uses_its_input_and_trains_the_lifter(frame, lift):
    torch.manual_seed(0)
    net = MoReMouseNet.from_config(tiny_cfg(frame=frame, lift=lift))
    cam = random_camera(2)
    K, R, t = cam.K, cam.R, cam.t
    img = torch.rand(1, 64, 64, 3)
    a = net.encode(img, K, t, R)
    b = net.encode(torch.ones_like(img), K, t, R)
    assert (a - b).norm() / a.norm() > 0.05
    a.square().mean().backward()
    assert net.lifter.proj[0].weight.grad.abs().sum() > 0
    if lift != "project":
        assert net.plane_lifter.proj[0].weight.grad.abs().sum() > 0
    with pytest.raises(ValueError, match="lift"):
        net.encode(img)


def test_unknown_lift_is_refused():
    with pytest.raises(ValueError, match="model.lift"):
        MoReMouseNet.from_config(tiny_cfg(lift="nearest"))


def test_pixel_aligned_model_conditions_every_field_query():
    torch.manual_seed(0)
    net = MoReMouseNet.from_config(tiny_cfg(frame="world", lift="pixel_aligned"))
    cam = random_camera(3)
    img = torch.rand(1, 64, 64, 3)
    tri = net.encode(img, cam.K, cam.t, cam.R)
    out = net.render_world(tri, cam.resized(16, 16), cam.R)
    assert out["rgb"].shape == (1, 1, 16, 16, 3)
    out["rgb"].mean().backward()
    assert net.pixel_features.net[0].weight.grad.abs().sum() > 0
    with pytest.raises(ValueError, match="pixel-aligned"):
        net.render_world(tri.detach(), cam, cam.R)  # a copy has lost the image conditioning
    with pytest.raises(ValueError, match="point_features"):
        net.field(tri, torch.zeros(1, 4, 3))


def test_lookup_points_reads_the_projected_pixel():
    from moremouse.models.lifting import lookup_points

    cam = random_camera(4)
    feat = torch.arange(64.0).view(1, 1, 8, 8)  # value = row * 8 + col of an 8x8 grid over the 64² image
    pts = torch.rand(1, 20, 3) * 0.4 - 0.2
    uv, _ = cam.project(pts[0])
    got = lookup_points(feat, pts, cam.K, cam.R, cam.t, (64, 64))[0, :, 0]
    # nearest cell centres bracket the bilinear value
    col, row = (uv[0, :, 0] / 8 - 0.5).clamp(0, 7), (uv[0, :, 1] / 8 - 0.5).clamp(0, 7)
    assert torch.allclose(got, row * 8 + col, atol=1e-3)


def test_pixel_unet_features_see_the_whole_image():
    """A U-Net pixel feature depends on pixels far from it (gradient through the whole image);
    the shallow map's (5×5 receptive field) does not."""
    from moremouse.models.lifting import PixelFeatures, PixelUNet

    torch.manual_seed(0)
    for net, far_reaches in ((PixelUNet(16), True), (PixelFeatures(16), False)):
        img = torch.rand(1, 64, 64, 3, requires_grad=True)
        feats = net(img)
        assert feats.shape == (1, 16, 64, 64)
        feats[0, :, 8, 8].sum().backward()
        assert bool(img.grad[0, 60, 60].abs().sum() > 0) is far_reaches
        assert img.grad[0, 8, 8].abs().sum() > 0


def test_pixel_encoder_option_builds_and_trains_the_unet():
    from moremouse.models.lifting import PixelUNet

    torch.manual_seed(0)
    net = MoReMouseNet.from_config(tiny_cfg(frame="world", lift="pixel_aligned", pixel_encoder="unet"))
    assert isinstance(net.pixel_features, PixelUNet)
    cam = random_camera(4)
    tri = net.encode(torch.rand(1, 64, 64, 3), cam.K, cam.t, cam.R)
    net.render_world(tri, cam.resized(16, 16), cam.R)["rgb"].mean().backward()
    assert net.pixel_features.stem[0].weight.grad.abs().sum() > 0
    with pytest.raises(ValueError, match="model.pixel_encoder"):
        MoReMouseNet.from_config(tiny_cfg(lift="pixel_aligned", pixel_encoder="resnet"))


def test_base_planes_add_a_learned_input_independent_triplane():
    from moremouse.models.triplane_decoder import TriplaneTransformer

    torch.manual_seed(0)
    plain = TriplaneTransformer(32, plane_size=4, channels=16, num_layers=1, num_heads=2, head_dim=8, out_channels=4,
                                upsample=2)
    assert plain.base_planes is None
    dec = TriplaneTransformer(32, plane_size=4, channels=16, num_layers=1, num_heads=2, head_dim=8, out_channels=4,
                              upsample=2, base_planes=True)
    assert dec.base_planes.shape == (1, 3, 4, 8, 8)
    ctx = torch.randn(2, 5, 32)
    out = dec(ctx)
    with torch.no_grad():
        dec.base_planes.add_(1.0)
    assert torch.allclose(dec(ctx) - out, torch.ones_like(out))  # added as is, to every scene
    dec(ctx).sum().backward()
    assert torch.allclose(dec.base_planes.grad, torch.full_like(dec.base_planes, 2.0))  # batch of 2
