"""DMTet renderer (stage 2): geometry, outputs, gradients, degenerate shapes, stage-2 config and init."""

import math

import pytest
import torch
from torch import nn

from moremouse.cameras import Cameras
from moremouse.geometry.marching_tets import marching_tets
from moremouse.losses import CompositeLoss
from moremouse.models import DMTetRenderer, MoReMouseNet, NeRFRenderer
from moremouse.systems.stages import checkpoint_stage, init_stage2, run_dir_of_checkpoint, stage2_config


class SphereField(nn.Module):
    """Raw density 10·(r - |x - c|) (+ the renderer's bias), constant colour; learnable r and c."""

    def __init__(self, radius=0.3, centre=(0.0, 0.0, 0.0), embedding_channels=3, offset=0.0):
        super().__init__()
        self.r = nn.Parameter(torch.tensor(float(radius)))
        self.c = nn.Parameter(torch.tensor(centre))
        self.offset = offset
        self.embedding_channels = embedding_channels
        self.deformation_scale = 1.0 / 64
        self.radius = 0.87

    def forward(self, triplanes, points, heads=None, point_features=None):
        d = (points - self.c).norm(dim=-1, keepdim=True)
        out = {}
        for h in heads:
            if h in ("density", "sdf"):
                out[h] = 10.0 * (self.r - d) + 3.0 + self.offset  # level set (raw 3 = -sdf_bias) at |x - c| = r
            elif h == "features":
                col = torch.tensor([0.2, 0.4, 0.6] + [0.5] * self.embedding_channels, dtype=points.dtype)
                out[h] = col.expand(*points.shape[:-1], -1) + 0 * d
            elif h == "deformation":
                out[h] = torch.zeros_like(points)
        return out


def look_at_cameras(n=2, size=48, dist=2.22, fov=29.86):
    f = 0.5 * size / math.tan(math.radians(fov) / 2)
    K = torch.tensor([[f, 0, size / 2], [0, f, size / 2], [0, 0, 1.0]]).expand(n, 3, 3).clone()
    Rs, ts = [], []
    for i in range(n):
        a = 2 * math.pi * i / n
        eye = torch.tensor([dist * math.sin(a), 0.0, dist * math.cos(a)])
        z = -eye / eye.norm()
        x = torch.linalg.cross(torch.tensor([0.0, 1.0, 0.0]), z)
        x = x / x.norm()
        y = torch.linalg.cross(z, x)
        R = torch.stack([x, y, z])
        Rs.append(R)
        ts.append(-R @ eye)
    return Cameras(K, torch.stack(Rs), torch.stack(ts), size, size)


def renderer(**kw):
    args = dict(grid_resolution=24, grid_bound=0.6, sdf_bias=-3.0)
    args.update(kw)
    return DMTetRenderer(**args)


def analytic_mask(cams, r):
    """Silhouette of a sphere of radius r at the origin seen by cams (V,H,W) bool."""
    out = []
    for i in range(len(cams)):
        origins, dirs = cams[i:i + 1].pixel_rays(None)
        o, d = origins.reshape(-1, 3), dirs.reshape(-1, 3)
        tca = -(o * d).sum(-1)
        dist2 = (o * o).sum(-1) - tca ** 2
        out.append((dist2 < r * r).view(cams.height, cams.width))
    return torch.stack(out)


def test_renders_sphere_silhouette_depth_and_keys():
    field, r = SphereField(0.3), renderer()
    cams = look_at_cameras(2)
    tri = torch.zeros(1, 3, 4, 8, 8)
    out = r(field, tri, cams)
    for k, c in (("rgb", 3), ("embedding", 3), ("opacity", 1), ("depth", 1), ("normal", 3)):
        assert out[k].shape == (1, 2, 48, 48, c), k
    pred = out["opacity"][0, ..., 0] > 0.5
    gt = analytic_mask(cams, 0.3)
    iou = (pred & gt).sum() / (pred | gt).sum()
    assert iou > 0.93, float(iou)
    centre = out["depth"][0, :, 24, 24, 0]
    assert torch.allclose(centre, torch.full_like(centre, 2.22 - 0.3), atol=0.03), centre
    # colour inside, white background outside; normals are unit inside, 0 outside
    assert torch.allclose(out["rgb"][0, 0, 24, 24], torch.tensor([0.2, 0.4, 0.6]), atol=1e-4)
    assert torch.allclose(out["rgb"][0, 0, 0, 0], torch.ones(3))
    assert torch.allclose(out["normal"][0, 0, 24, 24].norm(), torch.tensor(1.0), atol=1e-3)
    # NeRF-compatible: the same keys the losses read
    nerf = NeRFRenderer(num_samples=16)(field, tri, cams)
    assert {"rgb", "embedding", "opacity", "depth"} <= set(out) & set(nerf)
    assert out["num_faces"].item() > 100 and not out["empty"].item()


def test_silhouette_gradient_grows_the_sphere_towards_a_larger_target():
    field, r = SphereField(0.25), renderer()
    cams = look_at_cameras(2)
    target = analytic_mask(cams, 0.35).float()[None, ..., None]
    out = r(field, torch.zeros(1, 3, 4, 8, 8), cams)
    loss = CompositeLoss({"mask_bce": {"weight": 1.0}})({"opacity": out["opacity"].flatten(0, 1)},
                                                      {"mask": target.flatten(0, 1)})[0]
    loss.backward()
    assert field.r.grad is not None and field.r.grad < 0  # a larger radius lowers the loss
    # a target shifted to the image right pulls the centre towards the camera's +x axis
    field2 = SphereField(0.3)
    cams1 = look_at_cameras(1)
    out = r(field2, torch.zeros(1, 3, 4, 8, 8), cams1)
    shifted = torch.roll(analytic_mask(cams1, 0.3), 4, dims=2).float()[None, ..., None]
    ((out["opacity"] - shifted) ** 2).sum().backward()
    right = cams1.R[0, 0]  # the camera's x axis in world coordinates
    assert (field2.c.grad @ right) < 0  # descent moves the centre along +right


def test_band_evaluation_matches_dense_evaluation():
    field, r = SphereField(0.3, centre=(0.05, -0.02, 0.01)), renderer(grid_resolution=24)
    tri = torch.zeros(2, 3, 4, 8, 8)
    grid = r.grid(24, "cpu", torch.float32)
    s, verts, band, cross = r.grid_values(field, tri, grid)
    dense = r._query_s(field, tri, grid.verts[None].expand(2, -1, -1))
    assert torch.equal(s > 0, dense > 0)
    assert torch.allclose(s[band], dense[band].detach(), atol=1e-5)
    # gradients reach the field through the band only, with the dense values' derivative
    s[band].sum().backward()
    assert field.r.grad is not None and field.r.grad > 0


def test_empty_and_full_shapes_do_not_crash_and_are_regularised():
    r = renderer()
    cams = look_at_cameras(1)
    for offset, name in ((-100.0, "empty"), (+100.0, "full")):
        field = SphereField(0.3, offset=offset)
        out = r(field, torch.zeros(1, 3, 4, 8, 8), cams)
        assert out["empty"].item(), name
        assert torch.all(out["opacity"] == 0)
        assert out["reg_empty"].item() > 0
        out["reg_empty"].sum().backward()
        assert field.r.grad is not None
    out = r(SphereField(0.3), torch.zeros(1, 3, 4, 8, 8), cams)
    assert out["reg_empty"].item() == 0


def test_pixel_batch_matches_full_render():
    field, r = SphereField(0.3), renderer()
    cams = look_at_cameras(1)
    tri = torch.zeros(1, 3, 4, 8, 8)
    full = r(field, tri, cams)
    ij = torch.tensor([[24, 24], [0, 0], [20, 30]])
    pix = torch.stack([ij[:, 1], ij[:, 0]], -1).float()[None] + 0.5  # (V=1, R, 2) x, y
    part = r(field, tri, cams, pixels=pix)
    assert part["rgb"].shape == (1, 1, 3, 3)
    for n, (i, j) in enumerate(ij.tolist()):
        assert torch.allclose(part["rgb"][0, 0, n], full["rgb"][0, 0, i, j])


def test_extract_mesh_is_watertight_sphere():
    r = renderer(grid_resolution=32)
    (verts, faces), = r.extract_mesh(SphereField(0.3), torch.zeros(1, 3, 4, 8, 8))
    e = torch.cat([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    e = torch.sort(e, 1).values
    _, counts = torch.unique(e, dim=0, return_counts=True)
    assert torch.all(counts == 2)
    assert torch.allclose(verts.norm(dim=1), torch.full((verts.shape[0],), 0.3), atol=0.01)
    v0, v1, v2 = verts[faces[:, 0]], verts[faces[:, 1]], verts[faces[:, 2]]
    volume = (v0 * torch.linalg.cross(v1, v2)).sum() / 6
    assert abs(float(volume) / (4 / 3 * math.pi * 0.3 ** 3) - 1) < 0.05


def test_rejects_bad_options():
    with pytest.raises(ValueError, match="sdf_source"):
        DMTetRenderer(sdf_source="occupancy")
    with pytest.raises(ValueError, match="deformation_fraction"):
        DMTetRenderer(deformation_fraction=0.6)
    with pytest.raises(ValueError, match="grid_bound"):
        DMTetRenderer(radius=0.87, grid_bound=1.0)


@pytest.fixture()
def compose_train():
    from hydra import compose, initialize_config_module

    def _compose(overrides):
        with initialize_config_module(config_module="moremouse.configs", version_base=None):
            return compose("train", overrides=["paths.output_dir=/tmp/unused", *overrides])
    return _compose


def test_stage2_config_replaces_renderer_and_merges(compose_train):
    cfg = compose_train(["experiment=full"])
    cfg2 = stage2_config(cfg)
    assert cfg2.model.renderer.name == "dmtet" and "num_samples" not in cfg2.model.renderer
    assert cfg2.model.renderer.background == cfg.model.renderer.background
    assert cfg2.model.patch_size is None and cfg2.model.encoder == cfg.model.encoder
    assert set(cfg.loss.terms) < set(cfg2.loss.terms) and "sdf_sign" in cfg2.loss.terms
    assert cfg2.trainer.max_steps == cfg.stage2.trainer.max_steps and cfg2.trainer.accelerator == cfg.trainer.accelerator
    paper = stage2_config(compose_train(["experiment=paper_full", "model.encoder.pretrained=null"]))
    assert paper.model.renderer.sdf_bias == -4.0 and paper.trainer.max_epochs == 100
    assert paper.model.renderer.export_resolution == 256


def test_init_stage2_starts_from_stage1_weights(compose_train):
    cfg = compose_train(["experiment=full"])
    net1 = MoReMouseNet.from_config(cfg.model)
    net2 = MoReMouseNet.from_config(stage2_config(cfg).model)
    init_stage2(net2, net1)
    s1, s2 = net1.state_dict(), net2.state_dict()
    assert set(s1) == set(s2)
    last = [k for k in s2 if k.startswith("field.heads.deformation")][-2:]
    for k in s1:
        if k in last:
            assert torch.count_nonzero(s2[k]) == 0
        else:
            assert torch.equal(s1[k], s2[k]), k


def test_checkpoint_stage_layout(tmp_path):
    assert checkpoint_stage(None) == 1
    assert checkpoint_stage(str(tmp_path / "run" / "checkpoints" / "last.ckpt")) == 1
    assert checkpoint_stage(str(tmp_path / "run" / "stage2" / "checkpoints" / "last.ckpt")) == 2
    assert run_dir_of_checkpoint(str(tmp_path / "run" / "stage2" / "checkpoints" / "last.ckpt")) == tmp_path / "run"
    assert run_dir_of_checkpoint(str(tmp_path / "run" / "checkpoints" / "x.ckpt")) == tmp_path / "run"
    assert run_dir_of_checkpoint(str(tmp_path / "x.ckpt")) is None


def test_tiny_network_with_dmtet_trains_one_step(compose_train):
    cfg = stage2_config(compose_train(["experiment=full"]))
    net = MoReMouseNet.from_config(cfg.model)
    cams = look_at_cameras(1, size=32)
    img = torch.rand(2, 64, 64, 3)
    K = cams.K[:1].expand(2, 3, 3) * torch.tensor([2.0, 2.0, 1.0])[:, None]
    tri = net.encode(img, K, cams.t[:1].expand(2, 3), cams.R[:1].expand(2, 3, 3))
    out = net.render(tri, cams)
    assert out["rgb"].shape == (2, 1, 32, 32, 3)
    (out["rgb"].mean() + out["reg_empty"].sum() + out["reg_sdf_sign"].sum()).backward()
    assert any(p.grad is not None and p.grad.abs().sum() > 0 for p in net.decoder.parameters())


def test_extract_mesh_above_the_tet_limit_uses_marching_cubes_of_the_same_level_set():
    r = renderer(grid_resolution=16)
    (verts, faces), = r.extract_mesh(SphereField(0.3), torch.zeros(1, 3, 4, 8, 8), resolution=160)
    assert faces.shape[0] > 1000
    assert torch.allclose(verts.norm(dim=1), torch.full((verts.shape[0],), 0.3), atol=0.005)
    v0, v1, v2 = verts[faces[:, 0]], verts[faces[:, 1]], verts[faces[:, 2]]
    volume = (v0 * torch.linalg.cross(v1, v2)).sum() / 6
    assert abs(float(volume) / (4 / 3 * math.pi * 0.3 ** 3) - 1) < 0.02
