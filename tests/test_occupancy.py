"""Rendering speed paths: the field's no-grad blocks, occupancy grids, empty-space skipping and
early ray termination (issue #10 §5). Every fast path is checked against the dense render."""

import math

import pytest
import torch
from torch import nn

from moremouse.cameras.rigs import sphere_rig
from moremouse.models import MultiHeadMLPField, NeRFRenderer
from moremouse.models import field as field_module
from moremouse.models import nerf_renderer as renderer_module
from moremouse.models.occupancy import build_occupancy, grid_corners, lookup_occupancy, occupied_fraction


class Blobs(nn.Module):
    """Analytic scene: solid balls (centre, radius) with a steep edge, position-dependent colour
    and embedding, zero density elsewhere; counts the points it is asked about."""

    def __init__(self, balls=(((0.2, -0.1, 0.05), 0.25),), thin: bool = False):
        super().__init__()
        self.balls = [(torch.tensor(c), r) for c, r in balls]
        self.thin, self.queried = thin, 0

    def forward(self, triplanes, points, heads=None):
        self.queried += points.shape[0] * points.shape[1]
        d = torch.stack([(points - c).norm(dim=-1) - r for c, r in self.balls], -1).amin(-1, keepdim=True)
        if self.thin:  # a rod 0.02 thick along x, thinner than a grid cell and between grid corners
            d = torch.minimum(d, (points[..., 1:] - 0.027).norm(dim=-1, keepdim=True) - 0.01)
        raw = 12.0 - 400.0 * d.clamp_min(0)  # σ = exp(raw - 1): ~6e4 inside, ~0 a few cells out
        feats = torch.cat([torch.sigmoid(3 * points), torch.sigmoid(-2 * points)], -1)
        out = {"density": raw, "features": feats}
        return {k: out[k] for k in (heads or out)}


G = 16
CORNERS = (G + 1) ** 3  # density queries of a G³ grid


def psnr(a, b):
    return 10 * math.log10(1.0 / max(((a - b) ** 2).mean().item(), 1e-20))


def renderers(**kw):
    kw.setdefault("occupancy_resolution", G)
    return (NeRFRenderer(occupancy=False, **kw).eval(), NeRFRenderer(occupancy=True, **kw).eval())


def test_field_no_grad_blocks_match_autograd_path(monkeypatch):
    torch.manual_seed(0)
    monkeypatch.setattr(field_module, "NO_GRAD_BLOCK", 50)
    for aggregate, pc in (("concat", 0), ("sum", 5)):
        fld = MultiHeadMLPField(8, width=16, trunk_layers=3, aggregate=aggregate, point_channels=pc,
                                heads=("density", "features", "deformation"))
        tri, pts = torch.randn(2, 3, 8, 6, 6), torch.rand(2, 333, 3) * 1.6 - 0.8
        pf = torch.randn(2, 333, pc) if pc else None
        ref = fld(tri, pts, point_features=pf)  # autograd on: one pass, activations out of place
        with torch.no_grad():
            got = fld(tri, pts, point_features=pf)
        assert set(got) == set(ref) == {"density", "features", "deformation"}
        for k in ref:
            assert torch.allclose(got[k], ref[k], atol=1e-6), k


def _grads(outputs, inputs, weights):
    """Gradients of Σ w·output (fixed random weights per output) with respect to ``inputs``."""
    loss = sum((outputs[k] * weights[k]).sum() for k in weights)
    return torch.autograd.grad(loss, inputs, allow_unused=True)


def test_field_autograd_blocks_match_one_pass(monkeypatch):
    """With autograd on the CPU the field runs in blocks of GRAD_BLOCK points: the same outputs and
    gradients (triplanes, per-point features, weights) as one pass, to float rounding (atol 1e-6
    on outputs, 1e-5 relative on gradients: only the sums over points of the weight gradients are
    split)."""
    torch.manual_seed(0)
    for aggregate, pc in (("concat", 0), ("sum", 5)):
        fld = MultiHeadMLPField(8, width=16, trunk_layers=3, aggregate=aggregate, point_channels=pc,
                                heads=("density", "features", "deformation"))
        tri = torch.randn(2, 3, 8, 6, 6, requires_grad=True)
        pts = torch.rand(2, 333, 3) * 1.6 - 0.8
        pf = torch.randn(2, 333, pc, requires_grad=True) if pc else None
        inputs = [tri, *fld.parameters()] + ([pf] if pc else [])
        weights = {"density": torch.randn(2, 333, 1), "features": torch.randn(2, 333, 6),
                   "deformation": torch.randn(2, 333, 3)}
        monkeypatch.setattr(field_module, "GRAD_BLOCK", 10 ** 9)
        ref = fld(tri, pts, point_features=pf)
        ref_g = _grads(ref, inputs, weights)
        monkeypatch.setattr(field_module, "GRAD_BLOCK", 100)  # 50 points of each of the 2 scenes per block
        got = fld(tri, pts, point_features=pf)
        got_g = _grads(got, inputs, weights)
        for k in ref:
            assert torch.allclose(got[k], ref[k], atol=1e-6), k
        for a, b in zip(got_g, ref_g):
            assert torch.allclose(a, b, rtol=1e-5, atol=1e-6 * b.abs().max().item())


@pytest.mark.parametrize("mode", ["eval", "train", "normals", pytest.param("checkpoint", marks=pytest.mark.slow)])
def test_renderer_autograd_blocks_match_one_pass(monkeypatch, mode):
    """A dense render with autograd on the CPU runs its rays in blocks of GRAD_BLOCK samples: the
    same image and the same gradients as one pass (training mode: the same stratified samples;
    normals: through the double backward of the normal term; checkpointed blocks too)."""
    torch.manual_seed(0)
    fld = MultiHeadMLPField(8, width=16, trunk_layers=2, embedding_channels=3, heads=("density", "features"))
    tri = torch.randn(2, 3, 8, 6, 6, requires_grad=True)
    cams = sphere_rig(2, resolution=6)
    rnd = NeRFRenderer(num_samples=16, occupancy=False, checkpoint=mode == "checkpoint", density_activation="trunc_exp")
    rnd.train(mode != "eval")
    normals = mode == "normals"
    keys = ("rgb", "embedding", "opacity", "depth") + (("normal",) if normals else ())
    weights = {k: torch.randn(2, 2, 6, 6, {"rgb": 3, "embedding": 3, "normal": 3}.get(k, 1)) for k in keys}
    inputs = [tri, *fld.parameters()]
    results = []
    for block in (10 ** 9, 40):  # one pass; then 1 ray of 2 scenes x 16 samples per block
        monkeypatch.setattr(renderer_module, "GRAD_BLOCK", block)
        monkeypatch.setattr(field_module, "GRAD_BLOCK", block)
        torch.manual_seed(1)
        out = rnd(fld, tri, cams, normals=normals)
        results.append((out, _grads(out, inputs, weights)))
    (ref, ref_g), (got, got_g) = results
    for k in keys:
        assert torch.allclose(got[k], ref[k], atol=1e-6), k
    for a, b in zip(got_g, ref_g):
        assert torch.allclose(a, b, rtol=1e-5, atol=1e-6 * b.abs().max().item())


def test_occupancy_grid_covers_the_density_and_lookup_matches_cells():
    fld, tri = Blobs(), torch.zeros(1, 3, 1, 2, 2)
    grid = build_occupancy(fld, tri, 0.87, 16, 1e-3, torch.exp, -1.0, dilate=0)
    assert grid.shape == (1, 16, 16, 16) and 0 < occupied_fraction(grid) < 0.2
    # every point with σ > threshold lies in an occupied cell
    pts = torch.rand(1, 20000, 3) * 1.74 - 0.87
    sigma = torch.exp(fld(tri, pts)["density"][..., 0] - 1)
    occ = lookup_occupancy(grid, pts, 0.87)
    assert occ[sigma > 1e-3].all() and not occ[sigma < 1e-12].all()
    # lookup = the cell of floor((p + r) / cell)
    cell = ((pts[0] + 0.87) / (1.74 / 16)).floor().long().clamp(0, 15)
    assert torch.equal(occ[0], grid[0][cell[:, 0], cell[:, 1], cell[:, 2]])
    assert grid_corners(4, 1.0).shape == (125, 3)
    dilated = build_occupancy(fld, tri, 0.87, 16, 1e-3, torch.exp, -1.0, dilate=1)
    assert (dilated >= grid).all() and dilated.sum() > grid.sum()


@pytest.mark.parametrize("thin", [False, True])
def test_skipping_matches_dense_and_queries_fewer_points(thin):
    tri, cams = torch.zeros(1, 3, 1, 2, 2), sphere_rig(2, resolution=24)
    balls = (((0.2, -0.1, 0.05), 0.25), ((-0.45, 0.3, -0.2), 0.12))
    dense, fast = renderers(num_samples=64)
    fd, ff = Blobs(balls, thin), Blobs(balls, thin)
    with torch.no_grad():
        a, b = dense(fd, tri, cams), fast(ff, tri, cams)
    assert set(a) == set(b) == {"rgb", "embedding", "opacity", "depth", "distance"}
    assert psnr(a["rgb"], b["rgb"]) > 40 and psnr(a["embedding"], b["embedding"]) > 40
    assert (a["rgb"] - b["rgb"]).abs().max() < 0.02
    assert torch.allclose(a["opacity"], b["opacity"], atol=2e-3)
    assert torch.allclose(a["depth"], b["depth"], atol=5e-3)
    samples = ff.queried - CORNERS
    assert samples < 0.35 * fd.queried, (samples, fd.queried)


def test_early_termination_stops_rays_behind_an_opaque_surface():
    tri, cams = torch.zeros(1, 3, 1, 2, 2), sphere_rig(1, resolution=16)
    ball = (((0.0, 0.0, 0.0), 0.6),)  # big opaque ball: every ray hits it
    kw = dict(num_samples=128, occupancy=True, occupancy_dilate=0, occupancy_resolution=G)
    fast = NeRFRenderer(**kw).eval()
    stop = Blobs(ball)
    keep = Blobs(ball)
    no_stop = NeRFRenderer(termination=0.0, **kw).eval()
    with torch.no_grad():
        a, b = fast(stop, tri, cams), no_stop(keep, tri, cams)
    assert torch.allclose(a["rgb"], b["rgb"], atol=1e-3)
    assert stop.queried - CORNERS < 0.3 * (keep.queried - CORNERS)


def test_random_field_everything_occupied_equals_dense_batched():
    """A random MLP field has density everywhere: every cell is occupied, so the skipping path
    differs from the dense one only by early termination; two batch elements exercise packing."""
    torch.manual_seed(0)
    fld = MultiHeadMLPField(8, width=16, trunk_layers=2, embedding_channels=3)
    tri = torch.randn(2, 3, 8, 6, 6) * 3
    cams = [sphere_rig(2, resolution=10), sphere_rig(2, resolution=10, seed=3)]
    dense, fast = renderers(num_samples=24, termination=0.0, occupancy_resolution=None)  # G = 6, the triplanes' width
    with torch.no_grad():
        a, b = dense(fld, tri, cams), fast(fld, tri, cams)
    for k in a:
        assert torch.allclose(a[k], b[k], atol=1e-5), k


def test_normals_and_pixel_subsets_through_the_skipping_path():
    tri, cams = torch.zeros(1, 3, 1, 2, 2), sphere_rig(2, resolution=12)
    dense, fast = renderers(num_samples=64)
    fd, ff = Blobs(), Blobs()
    with torch.no_grad():
        a = dense(fd, tri, cams, normals=True)
        b = fast(ff, tri, cams, normals=True)
        idx = torch.tensor([[0, 77, 70], [143, 66, 65]])
        pix = torch.stack([(idx % 12).float() + 0.5, (idx // 12).float() + 0.5], -1)
        sub = fast(Blobs(), tri, cams, pixels=pix)
    assert ff.queried < 0.8 * fd.queried  # the skipping path ran
    assert torch.allclose(a["normal"], b["normal"], atol=2e-3)
    assert a["normal"].norm(dim=-1).max() > 0.9  # some pixels see the ball
    gathered = torch.stack([b["rgb"][0, v].reshape(144, 3)[idx[v]] for v in range(2)])
    assert torch.allclose(sub["rgb"][0], gathered, atol=1e-5)


def test_training_renders_stay_dense_and_opt_out():
    tri, cams = torch.zeros(1, 3, 1, 2, 2), sphere_rig(1, resolution=8)
    rnd = NeRFRenderer(num_samples=16, occupancy=True).eval()
    fld = Blobs()
    out = rnd(fld, tri, cams)  # autograd on: no grid, every sample
    assert fld.queried == 64 * 16
    off = NeRFRenderer(num_samples=16, occupancy=False).eval()
    with torch.no_grad():
        fld.queried = 0
        ref = off(fld, tri, cams)
    assert fld.queried == 64 * 16 and torch.equal(out["rgb"].detach(), ref["rgb"])


def test_empty_scene_and_bad_options():
    tri, cams = torch.zeros(1, 3, 1, 2, 2), sphere_rig(1, resolution=16)
    empty = Blobs(balls=(((5.0, 5.0, 5.0), 0.1),))  # outside the sphere: nothing occupied
    with torch.no_grad():
        out = NeRFRenderer(num_samples=8, background="black", occupancy_resolution=8).eval()(empty, tri, cams)
    assert out["rgb"].abs().max() == 0 and out["embedding"].shape == (1, 1, 16, 16, 3)
    assert empty.queried < 9 ** 3 + 10  # the grid's corners (and a probe), no samples
    for bad in (dict(occupancy_resolution=0), dict(termination=1.0), dict(occupancy_dilate=-1)):
        with pytest.raises(ValueError, match="occupancy"):
            NeRFRenderer(**bad)


def test_small_renders_stay_dense_when_the_grid_costs_more():
    tri, cams = torch.zeros(1, 3, 1, 2, 2), sphere_rig(1, resolution=8)
    fld = Blobs()
    with torch.no_grad():  # 8² rays x 16 samples = 1024 < 2·17³: a grid would cost more than it saves
        NeRFRenderer(num_samples=16, occupancy_resolution=16).eval()(fld, tri, cams)
    assert fld.queried == 64 * 16
    assert NeRFRenderer().grid_resolution(torch.zeros(1, 3, 8, 5, 7)) == 7
