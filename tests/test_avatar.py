"""AGAM avatar (issue #13 §1): UV layout, StyleUNet, posing, rotations, loss, scoring, config schema."""

import inspect
import math

import pytest
import torch

from moremouse.avatar import AGAMAvatar, AvatarLoss, ModulatedConv2d, StyleUNet, build_uv_layout
from moremouse.avatar.evaluate import mask_bbox, score_views, summarise
from moremouse.avatar.loss import masked_tv
from moremouse.avatar.uv_layout import texel_attributes
from moremouse.cameras import dannce_like_rig
from moremouse.geometry.rotations import axis_angle_to_matrix, orthonormalise, quat_to_matrix
from moremouse.render.gaussians import covariance_3d

BODY = {"name": "procedural", "target_vertices": 600}


@pytest.fixture(scope="module")
def avatar():
    torch.manual_seed(0)
    return AGAMAvatar(BODY, uv_resolution=32, depth=2, base_channels=4, style_dim=8, embedding=False)


def _pose(body, seed=0, scale=1.0):
    g = torch.Generator().manual_seed(seed)
    p = body.rest_params(1)
    p.theta = p.theta + 0.25 * torch.randn(p.theta.shape, generator=g)
    p.rotation = torch.tensor([[0.1, -0.3, 1.2]])
    p.translation = torch.tensor([[5.0, -3.0, 30.0]])
    p.scale = torch.tensor([[scale]])
    return p


def test_uv_rasterization_covers_every_face(avatar):
    body, lay = avatar.body, avatar.layout
    assert set(lay.face_id.tolist()) == set(range(body.num_faces))  # every face owns >= 1 Gaussian
    assert lay.num_texels == int((~lay.fallback).sum()) and lay.num_texels > 0
    grid = lay.pixel[~lay.fallback]
    assert grid.unique().numel() == grid.numel()  # one Gaussian per valid texel
    assert bool(lay.valid.reshape(-1)[grid].all())
    assert torch.allclose(lay.bary.sum(-1), torch.ones(lay.num_gaussians)) and bool((lay.bary >= 0).all())
    assert torch.allclose(lay.weights.sum(-1), torch.ones(lay.num_gaussians), atol=1e-5)
    # each grid texel's centre lies in its face's UV triangle at its barycentrics
    U = lay.resolution
    uv = body.uvs[body.uv_faces[lay.face_id]]  # (N,3,2)
    xy = torch.einsum("nk,nkc->nc", lay.bary, torch.stack([uv[..., 0] * U, (1 - uv[..., 1]) * U], -1))
    centre = torch.stack([grid % U, grid // U], -1).float() + 0.5
    assert torch.allclose(xy[~lay.fallback], centre, atol=1e-3)
    # rest positions are the barycentric blend of the face's rest vertices
    expect = torch.einsum("nk,nkc->nc", lay.bary, body.rest_vertices[body.faces[lay.face_id]])
    assert torch.allclose(lay.mu0, expect, atol=1e-4)


def test_uv_layout_counts_grow_with_resolution(avatar):
    body = avatar.body
    small = build_uv_layout(body.rest_vertices, body.faces, body.uvs, body.uv_faces, body.skin_weights, 16)
    assert small.num_texels < avatar.layout.num_texels
    assert int(small.fallback.sum()) > int(avatar.layout.fallback.sum())  # coarser maps: more faces fall back


def test_position_map_lbs_matches_mesh_lbs_at_vertices(avatar):
    """Texels moved to a barycentric corner: D_Ψl(μ0) equals the skinned mesh vertex, and with Δμ = 0
    the world-frame Gaussian centre equals the fully posed vertex (Ψ_g applied)."""
    body = avatar.body
    lay = avatar.layout
    k = torch.arange(lay.num_gaussians) % 3
    bary = torch.nn.functional.one_hot(k, 3).float()
    mu0, w, _ = texel_attributes(bary, lay.vert_idx, body.rest_vertices, body.skin_weights)
    old = (avatar.uv_mu0, avatar.uv_weights, avatar.offset_scale_mm)
    try:
        avatar.uv_mu0, avatar.uv_weights, avatar.offset_scale_mm = mu0, w, 0.0
        pose = _pose(body, seed=1, scale=1.1)
        verts_local = body(pose.local()).vertices[0]
        corner = lay.vert_idx[torch.arange(lay.num_gaussians), k]
        mu_l = avatar.deform(avatar.texel_transforms(pose), avatar.uv_mu0)[0]
        assert torch.allclose(mu_l, verts_local[corner], atol=1e-3)
        with torch.no_grad():
            g = avatar(pose)
        assert torch.allclose(g["means"][0], body(pose).vertices[0][corner], atol=1e-3)
    finally:
        avatar.uv_mu0, avatar.uv_weights, avatar.offset_scale_mm = old


def test_global_pose_rotates_gaussians_rigidly(avatar):
    """Ψ_g only moves the avatar: centres by s·R·x + t, covariances by s²·R Σ Rᵀ."""
    body = avatar.body
    p0 = _pose(body, seed=2)
    p1 = _pose(body, seed=2, scale=1.3)
    p1.rotation = torch.tensor([[0.7, 0.2, -0.4]])
    with torch.no_grad():
        a, b = avatar(p0.local()), avatar(p1)
    R = axis_angle_to_matrix(p1.rotation)[0]
    assert torch.allclose(b["means"][0], 1.3 * a["means"][0] @ R.T + p1.translation, atol=1e-3)
    Sa, Sb = covariance_3d(a["quats"][0], a["scales"][0]), covariance_3d(b["quats"][0], b["scales"][0])
    assert torch.allclose(Sb, 1.69 * R @ Sa @ R.T, atol=1e-4 * float(Sa.abs().max()))


def test_gaussian_rotation_is_blended_lbs_rotation_times_predicted(avatar):
    body = avatar.body
    pose = _pose(body, seed=3).local()
    with torch.no_grad():
        g = avatar(pose)
        maps = avatar.predict_maps(avatar.position_map(avatar.deform(avatar.texel_transforms(pose), avatar.uv_mu0)),
                                   pose)
    q_pred = avatar._layout().gather(maps["rotation"])[0] + torch.tensor([1.0, 0, 0, 0])
    R_lbs = orthonormalise(avatar.texel_transforms(pose)[0, :, :, :3])
    R_n = quat_to_matrix(avatar.quat_rest)  # +z onto the rest face normal (surfel start)
    assert torch.allclose(quat_to_matrix(g["quats"][0]), R_lbs @ quat_to_matrix(q_pred) @ R_n, atol=1e-4)
    normals = torch.nn.functional.normalize(torch.linalg.cross(*(lambda p: (p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]))(
        body.rest_vertices[body.faces[avatar.layout.face_id]])), dim=-1)
    ok = torch.isfinite(normals).all(-1)
    assert torch.allclose(R_n[ok][..., 2], normals[ok], atol=1e-4)


def test_gradients_reach_every_map_and_network(avatar):
    body = avatar.body
    avatar.zero_grad()
    pose = _pose(body, seed=4)
    g = avatar(pose)
    for m in g["maps"].values():
        m.retain_grad()
    cams = dannce_like_rig().resized(48, 43)[:2]
    pred = avatar.splat(g, 0, cams)
    target = {"rgb": torch.rand_like(pred["rgb"]), "mask": torch.rand_like(pred["mask"])}
    total, terms = AvatarLoss(lpips=0.0, tv=0.01, offset=0.01, mask=0.1)(pred, target, g)
    assert set(terms) == {"l1", "ssim", "tv", "offset", "mask"}
    total.backward()
    for name, m in g["maps"].items():
        assert m.grad is not None and float(m.grad.abs().sum()) > 0, name
    for name, p in avatar.named_parameters():
        assert p.grad is not None and float(p.grad.abs().sum()) > 0, name


def test_render_outputs_and_pose_batches(avatar):
    body = avatar.body
    cams = dannce_like_rig().resized(40, 36)[:3]
    pose = _pose(body, seed=5)
    pose.translation = torch.tensor([[0.0, 0.0, 30.0]])
    with torch.no_grad():
        out = avatar.render(pose, cams)
        per_view = avatar.render(type(pose).cat([pose] * 3), cams)
    assert out["rgb"].shape == (3, 36, 40, 3) and out["mask"].shape == (3, 36, 40, 1) and out["depth"].shape[-1] == 1
    assert float(out["mask"].max()) > 0.5 and float(out["mask"].min()) >= 0
    assert torch.allclose(out["rgb"], per_view["rgb"], atol=1e-5)
    with pytest.raises(ValueError, match="poses for"):
        avatar.render(type(pose).cat([pose] * 2), cams)


def test_supersample_is_the_box_filtered_larger_render(avatar):
    """supersample=k renders at k× the camera size and averages k×k blocks (colour, alpha, depth by alpha)."""
    import torch.nn.functional as F

    from moremouse.errors import ConfigError

    cams = dannce_like_rig().resized(40, 36)[:2]
    pose = _pose(avatar.body, seed=5)
    pose.translation = torch.tensor([[0.0, 0.0, 30.0]])
    with torch.no_grad():
        gauss = avatar(pose)
        big = avatar.splat(gauss, 0, cams.resized(80, 72))
        avatar.supersample = 2
        try:
            ss = avatar.splat(gauss, 0, cams)
        finally:
            avatar.supersample = 1
        plain = avatar.splat(gauss, 0, cams)
    pool = lambda x: F.avg_pool2d(x.permute(0, 3, 1, 2), 2).permute(0, 2, 3, 1)  # noqa: E731
    assert ss["rgb"].shape == plain["rgb"].shape == (2, 36, 40, 3)
    torch.testing.assert_close(ss["rgb"], pool(big["rgb"]))
    torch.testing.assert_close(ss["mask"], pool(big["mask"]))
    hit = ss["mask"] > 0.5
    torch.testing.assert_close(ss["depth"][hit], (pool(big["depth"] * big["mask"]) / pool(big["mask"]))[hit])
    assert float((ss["mask"] - plain["mask"]).abs().max()) > 0.05  # it is a different (antialiased) picture
    with pytest.raises(ConfigError, match="supersample"):
        AGAMAvatar(BODY, uv_resolution=16, depth=1, base_channels=4, style_dim=8, embedding=False, supersample=0)


def test_knn_init_size_is_the_neighbour_spacing():
    """init_size=knn: in-plane surfel size = init_scale × mean distance to the 3 nearest Gaussians."""
    from moremouse.avatar.model import knn_spacing
    from moremouse.errors import ConfigError

    g = torch.stack(torch.meshgrid(torch.arange(6.0), torch.arange(5.0), indexing="ij"), -1).reshape(-1, 2) * 0.4
    grid = torch.cat([g, torch.zeros(len(g), 1)], 1)
    sp = knn_spacing(grid)
    assert sp.shape == (30,) and torch.allclose(sp[7], torch.tensor(0.4))  # an inner point: 3 neighbours at 0.4
    assert float(sp.max()) <= 0.4 * (1 + 2 ** 0.5 + 1) / 3 + 1e-6
    assert knn_spacing(grid[:1]).tolist() == [0.0]
    av = AGAMAvatar(BODY, uv_resolution=16, depth=1, base_channels=4, style_dim=8, embedding=False, init_size="knn",
                    init_scale=0.5, init_thickness=0.2)
    expect = (0.5 * knn_spacing(av.layout.mu0)).clamp_min(1e-4)
    torch.testing.assert_close(av.log_scale0[:, 0].exp(), expect)
    torch.testing.assert_close(av.log_scale0[:, 2].exp(), 0.2 * expect)
    with pytest.raises(ConfigError, match="init_size"):
        AGAMAvatar(BODY, uv_resolution=16, depth=1, base_channels=4, style_dim=8, embedding=False, init_size="area")


def test_bake_texture_recovers_a_texture_from_views():
    """real_frame.bake_texture (the leak-free real-frame reference): a texture baked from renders of a
    textured mesh re-renders those views far closer than a flat texture, and an unseen texel gets the
    mean colour."""
    from moremouse.avatar.real_frame import bake_texture
    from moremouse.metrics.image import psnr
    from moremouse.registry import build, build_from_cfg

    body = build_from_cfg("body", dict(BODY))
    pose = body.rest_params(1)
    verts = body(pose).vertices[0] + torch.tensor([0.0, 0.0, 30.0])
    mesh = {"vertices": verts, "faces": body.faces, "uvs": body.uvs, "uv_faces": body.uv_faces}
    cams = dannce_like_rig().resized(96, 85)
    rend = build("renderer", "mesh", soft_silhouette=False, background=(0.0, 0.0, 0.0))
    tex_true = torch.rand(8, 8, 3).repeat_interleave(8, 0).repeat_interleave(8, 1)  # blocky 64² texture
    with torch.no_grad():
        gt = rend(verts, body.faces, cams, uvs=body.uvs, uv_faces=body.uv_faces, texture=tex_true)
        baked = bake_texture(mesh, cams, gt["rgb"], gt["alpha"], size=64)
        again = rend(verts, body.faces, cams, uvs=body.uvs, uv_faces=body.uv_faces, texture=baked)
        flat = rend(verts, body.faces, cams, uvs=body.uvs, uv_faces=body.uv_faces,
                    texture=tex_true.mean((0, 1)).expand(64, 64, 3).contiguous())
    inside = gt["alpha"] > 0.5
    err = lambda x: float(((x["rgb"] - gt["rgb"]) ** 2)[inside.expand_as(gt["rgb"])].mean())  # noqa: E731
    assert baked.shape == (64, 64, 3) and float(baked.min()) >= 0 and float(baked.max()) <= 1
    assert err(again) < 0.3 * err(flat), (err(again), err(flat))
    assert float(psnr(again["rgb"], gt["rgb"]).mean()) > float(psnr(flat["rgb"], gt["rgb"]).mean()) + 3


def test_embedding_channels_rendered():
    av = AGAMAvatar(BODY, uv_resolution=16, depth=1, base_channels=4, style_dim=8, embedding=True)
    assert av.layout.embedding.shape == (av.num_gaussians, 3)
    pose = av.body.rest_params(1)
    pose.translation = torch.tensor([[0.0, 0.0, 30.0]])
    with torch.no_grad():
        out = av.render(pose, dannce_like_rig().resized(32, 28)[:1])
    assert out["embedding"].shape == (1, 28, 32, 3) and float(out["embedding"].max()) > 0.05




def test_modulated_conv_is_a_conv_with_style_scaled_inputs():
    torch.manual_seed(0)
    conv = ModulatedConv2d(3, 5, 3, style_dim=4, demodulate=False)
    x, style = torch.randn(2, 3, 8, 8), torch.randn(2, 4)
    s = conv.affine(style)
    ref = torch.stack([torch.nn.functional.conv2d(x[i:i + 1] * s[i][None, :, None, None], conv.weight * conv.scale,
                                                  conv.bias, padding=1)[0] for i in range(2)])
    assert torch.allclose(conv(x, style), ref, atol=1e-5)
    demod = ModulatedConv2d(16, 8, 3, style_dim=4)
    with torch.no_grad():
        demod.affine.weight.normal_()
    y = demod(torch.randn(4, 16, 16, 16), torch.randn(4, 4) * 3)
    assert 0.5 < float(y.std()) < 2.0  # demodulation keeps unit-scale outputs whatever the style


def test_styleunet_shapes_and_pose_code():
    net = StyleUNet(3, 7, base_channels=4, depth=2, style_dim=8, pose_dim=6)
    x = torch.randn(2, 3, 16, 16)
    y1, y2 = net(x, torch.zeros(2, 6)), net(x, torch.ones(2, 6))
    assert y1.shape == (2, 7, 16, 16) and not torch.allclose(y1, y2)
    with pytest.raises(ValueError, match="divisible"):
        net(torch.randn(1, 3, 18, 18), torch.zeros(1, 6))
    with pytest.raises(ValueError, match="pose code"):
        net(x)


def test_masked_tv_ignores_texels_outside_the_atlas():
    valid = torch.zeros(8, 8, dtype=torch.bool)
    valid[2:6, 2:6] = True
    m = torch.zeros(1, 1, 8, 8)
    m[..., 0, :] = 5.0  # outside the atlas: free
    assert float(masked_tv({"a": m}, valid)) == 0.0
    m[..., 3, 3] = 1.0
    assert float(masked_tv({"a": m}, valid)) > 0


def test_loss_lpips_absent_without_real_trunk(tmp_path):
    loss = AvatarLoss(lpips=0.1, lpips_trunk=str(tmp_path / "missing.pth"))
    assert loss.lpips_status.startswith("absent") and loss.active_weights["lpips"] == 0.0
    assert AvatarLoss(lpips=0.0).lpips_status.startswith("not in objective")
    p = {"rgb": torch.rand(2, 16, 16, 3)}
    g = {"maps": {"x": torch.zeros(1, 1, 4, 4)}, "valid": torch.ones(4, 4, dtype=torch.bool), "offsets": torch.zeros(1, 3, 3)}
    total, terms = loss(p, {"rgb": p["rgb"]}, g)
    assert "lpips" not in terms and float(total) == pytest.approx(0.0, abs=1e-5)


def test_mask_bbox_and_scores():
    m = torch.zeros(20, 30, 1)
    m[5:9, 10:25] = 1
    assert mask_bbox(m) == (1, 12, 10, 25)  # grown to SSIM's 11 px
    gt = torch.rand(1, 20, 30, 3)
    pred = gt.clone()
    pred[0, 0, 0] = 0.0  # outside the box: ignored
    pred[0, 6, 12] += 0.1
    sc = score_views(pred, m[None], gt, m[None])
    assert sc["psnr"][0] > 30 and sc["iou"][0] == 1.0 and sc["lpips"] == [None]
    rows = [{"group": "novel_both", **{k: v[0] for k, v in sc.items()}}]
    assert summarise(rows)["novel_both"]["views"] == 1


def test_config_schema_matches_the_code():
    from moremouse.avatar.loss import AvatarLoss as L
    from moremouse.utils.config_checks import SCHEMAS

    args = [p for p in inspect.signature(AGAMAvatar).parameters if p != "body"]
    assert sorted(SCHEMAS["avatar"]) == sorted(args + ["loss"])
    assert sorted(SCHEMAS["avatar.loss"]) == sorted(inspect.signature(L).parameters)
    from omegaconf import OmegaConf
    from pathlib import Path

    root = Path(__file__).resolve().parents[1] / "configs"
    for name in ("tiny", "paper"):
        cfg = OmegaConf.load(root / "avatar" / f"{name}.yaml")
        assert sorted(cfg) == sorted(SCHEMAS["avatar"]) and sorted(cfg.loss) == sorted(SCHEMAS["avatar.loss"])
    for name in ("agam", "agam_paper"):
        cfg = OmegaConf.load(root / "experiment" / f"{name}.yaml")
        assert sorted(cfg.avatar_data) == sorted(SCHEMAS["avatar_data"])
    assert math.isclose(OmegaConf.load(root / "avatar" / "paper.yaml").loss.ssim, 0.2)
