"""Gaussian splatting renderer: projection vs gsplat's torch reference, tiled vs brute-force
compositing, gradients (float64 gradcheck), degenerate inputs, CUDA parity with gsplat."""

from __future__ import annotations

import importlib.util
import math
import pathlib

import pytest
import torch

from moremouse.cameras import Cameras, sphere_rig
from moremouse.registry import build
from moremouse.render.gaussians import (GaussianRenderer, covariance_3d, project_gaussians, rasterize_bruteforce,
                                        rasterize_torch)


def random_scene(n: int, channels: int = 3, dtype=torch.float64, seed: int = 0, spread: float = 0.3,
                 scale=(0.01, 0.06)):
    g = torch.Generator().manual_seed(seed)
    means = torch.randn(n, 3, generator=g, dtype=dtype) * spread
    quats = torch.randn(n, 4, generator=g, dtype=dtype)
    quats = quats / quats.norm(dim=-1, keepdim=True)
    scales = scale[0] + (scale[1] - scale[0]) * torch.rand(n, 3, generator=g, dtype=dtype)
    opac = torch.rand(n, generator=g, dtype=dtype)
    colors = torch.rand(n, channels, generator=g, dtype=dtype)
    return means, quats, scales, opac, colors


def rig(n: int, res: int, dtype=torch.float64, height=None) -> Cameras:
    cams = sphere_rig(n, resolution=res, seed=1, jitter=0.1).to(dtype=dtype)
    if height is not None:  # non-square image, principal point off-centre
        cams = Cameras(cams.K, cams.R, cams.t, res, height, names=list(cams.names))
    return cams


def _gsplat_torch_impl():
    """gsplat's pure-PyTorch reference module, loaded by path so no CUDA extension is touched."""
    spec = importlib.util.find_spec("gsplat")
    if spec is None or not spec.submodule_search_locations:
        pytest.skip("gsplat is not installed (pip install gsplat) - no reference to compare with")
    path = pathlib.Path(list(spec.submodule_search_locations)[0]) / "cuda" / "_torch_impl.py"
    if not path.is_file():
        pytest.skip(f"gsplat has no pure-torch reference at {path}")
    mod_spec = importlib.util.spec_from_file_location("_gsplat_torch_impl_ref", path)
    mod = importlib.util.module_from_spec(mod_spec)
    mod_spec.loader.exec_module(mod)
    return mod


def test_projection_matches_gsplat_reference():
    ref = _gsplat_torch_impl()
    means, quats, scales, _, _ = random_scene(400, spread=0.5, scale=(0.001, 0.2))
    cams = rig(4, 64, height=48)
    W, H = cams.width, cams.height
    cov_ours = covariance_3d(quats, scales)
    cov_ref, _ = ref._quat_scale_to_covar_preci(quats, scales, compute_preci=False)
    torch.testing.assert_close(cov_ours, cov_ref, rtol=1e-10, atol=1e-12)
    proj = project_gaussians(means, cov_ours, cams.viewmats, cams.K, W, H, near=0.01, far=100.0)
    radii_ref, m2d_ref, depth_ref, conics_ref, comp_ref = ref._fully_fused_projection(
        means, cov_ref, cams.viewmats, cams.K, W, H, eps2d=0.3, near_plane=0.01, far_plane=100.0,
        calc_compensations=True)
    vis_ref = (radii_ref > 0).all(-1)
    assert vis_ref.sum() > 100
    torch.testing.assert_close(proj.depths, depth_ref)
    torch.testing.assert_close(proj.means2d[vis_ref], m2d_ref[vis_ref])
    torch.testing.assert_close(proj.conics[vis_ref], conics_ref[vis_ref])
    torch.testing.assert_close(proj.compensation[vis_ref], comp_ref[vis_ref])
    # Intermediate steps agree too (world->camera, Jacobian projection).
    mc, cc = ref._world_to_cam(means, cov_ref, cams.viewmats)
    m2, c2 = ref._persp_proj(mc, cc, cams.K, W, H)
    torch.testing.assert_close(proj.cov2d, c2 + 0.3 * torch.eye(2, dtype=c2.dtype))
    # Radii: ours are 3σ of the major axis, computed here from gsplat's conics.
    a, b, c = conics_ref.unbind(-1)
    det = a * c - b * b
    cov = torch.stack([c / det, -b / det, a / det], -1)  # inverse of the conic = dilated Σ2d
    mid = 0.5 * (cov[..., 0] + cov[..., 2])
    lam = mid + torch.sqrt((mid ** 2 - (cov[..., 0] * cov[..., 2] - cov[..., 1] ** 2)).clamp_min(0))
    r_expect = torch.ceil(3.0 * lam.sqrt())
    both = vis_ref & proj.visible
    assert both.sum() > 0.95 * vis_ref.sum()
    torch.testing.assert_close(proj.radii[both].double(), r_expect[both])
    # Culling differs only where the two footprints straddle the image border.
    assert (vis_ref ^ proj.visible).float().mean() < 0.05


@pytest.mark.parametrize("tile_size,antialiased", [(16, False), (8, False), (16, True)])
def test_tiled_matches_bruteforce(tile_size, antialiased):
    means, quats, scales, opac, colors = random_scene(300, channels=5)
    cams = rig(3, 40, height=36)
    bg = torch.tensor([0.2, 0.4, 0.6, 0.0, 1.0], dtype=torch.float64)
    kw = dict(width=cams.width, height=cams.height, near=0.01, far=100.0, backgrounds=bg, antialiased=antialiased)
    a = rasterize_torch(means, quats, scales, opac, colors, cams.viewmats, cams.K, tile_size=tile_size,
                        max_entries=20_000, **kw)  # small chunks: many chunks exercised
    b = rasterize_bruteforce(means, quats, scales, opac, colors, cams.viewmats, cams.K, **kw)
    assert a["alpha"].max() > 0.9 and a["alpha"].min() < 0.1  # a non-trivial picture
    for k in ("colors", "alpha", "depth"):
        assert a[k].shape == b[k].shape
        torch.testing.assert_close(a[k], b[k], rtol=0, atol=1e-5)
    # Early termination is active: some pixels saturate (the antialiased scene is fainter).
    assert (1 - a["alpha"]).min() < (1e-2 if antialiased else 1e-3)


def test_float32_matches_bruteforce_and_renderer_interface():
    means, quats, scales, opac, colors = random_scene(200, channels=4, dtype=torch.float32, seed=3)
    cams = rig(2, 32, dtype=torch.float32)
    r = build("splatter", "gaussians", backend="torch")
    assert isinstance(r, GaussianRenderer)
    out = r(means, quats, scales, opac, colors, cams)
    ref = rasterize_bruteforce(means, quats, scales, opac, colors, cams.viewmats, cams.K, 32, 32,
                               near=cams.near, far=cams.far)
    assert out["colors"].shape == (2, 32, 32, 4) and out["alpha"].shape == out["depth"].shape == (2, 32, 32, 1)
    for k in ("colors", "alpha", "depth"):
        torch.testing.assert_close(out[k], ref[k], rtol=1e-5, atol=1e-5)
    out2 = r(means, quats, scales, opac, colors, cams.viewmats, Ks=cams.K, width=32, height=32)
    torch.testing.assert_close(out2["colors"], out["colors"])


def test_gradcheck_float64():
    means, quats, scales, opac, colors = random_scene(6, channels=4, seed=5, spread=0.15, scale=(0.04, 0.12))
    opac = 0.3 + 0.6 * opac  # keep away from the 1/255 and 0.99 clamps
    cams = rig(2, 12, height=10)
    params = [x.clone().requires_grad_() for x in (means, quats, scales, opac, colors)]

    def f(*p):
        out = rasterize_torch(*p, cams.viewmats, cams.K, 12, 10, tile_size=4, near=0.01, far=100.0)
        return out["colors"], out["alpha"], out["depth"]

    assert f(*params)[1].max() > 0.3
    # fast_mode checks random vector-Jacobian-vector products (the full Jacobian would need one
    # backward pass per output pixel).
    assert torch.autograd.gradcheck(f, params, eps=1e-6, atol=1e-5, rtol=1e-4, fast_mode=True)
    # And the full Jacobian of a scalar projection of every output.
    wts = [torch.rand_like(o, generator=torch.Generator().manual_seed(i)) for i, o in enumerate(f(*params))]
    assert torch.autograd.gradcheck(lambda *p: sum((o * w).sum() for o, w in zip(f(*p), wts)), params,
                                    eps=1e-6, atol=1e-5, rtol=1e-4)


def test_degenerate_inputs_are_finite():
    means, quats, scales, opac, colors = random_scene(50, dtype=torch.float32)
    cams = rig(2, 32, dtype=torch.float32)
    scales[:10] = 0.0  # zero scale: the low-pass filter keeps a 1-pixel splat
    cam_c = cams.centers[0]
    means[10:20] = cam_c + (cam_c - means[10:20].mean(0)) * 0.5  # behind camera 0
    means[20] = cam_c  # exactly at the camera centre
    params = [x.clone().requires_grad_() for x in (means, quats, scales, opac, colors)]
    r = GaussianRenderer(backend="torch")
    out = r(*params, cams, backgrounds=torch.ones(3))
    assert all(torch.isfinite(out[k]).all() for k in ("colors", "alpha", "depth"))
    (out["colors"].sum() + out["depth"].sum()).backward()
    assert all(torch.isfinite(p.grad).all() for p in params)
    empty = [x[:0].clone().requires_grad_() for x in (means, quats, scales, opac, colors)]
    out = r(*empty, cams, backgrounds=torch.tensor([0.1, 0.2, 0.3]))
    assert out["colors"].shape == (2, 32, 32, 3) and out["alpha"].abs().max() == 0
    torch.testing.assert_close(out["colors"][0, 0, 0], torch.tensor([0.1, 0.2, 0.3]))
    out["colors"].sum().backward()  # still differentiable, with zero gradients
    assert empty[0].grad is not None and empty[0].grad.numel() == 0


def test_bad_input_messages():
    means, quats, scales, opac, colors = random_scene(5, dtype=torch.float32)
    cams = rig(1, 16, dtype=torch.float32)
    r = GaussianRenderer(backend="torch")
    with pytest.raises(ValueError, match="quats"):
        r(means, quats[:, :3], scales, opac, colors, cams)
    with pytest.raises(ValueError, match="Ks"):
        r(means, quats, scales, opac, colors, cams.viewmats)
    with pytest.raises(ValueError, match="backend"):
        GaussianRenderer(backend="optix")

def test_antialiased_compensation_keeps_splat_weight():
    """Antialiased mode: compensation = sqrt(det Σ2d / det(Σ2d + eps·I)), so a sub-pixel splat's summed
    alpha stays the undilated Gaussian's integral 2π·o·sqrt(det Σ2d) wherever it falls on the pixel
    grid; classic dilation grows it, and an undilated splat's sum aliases with its sub-pixel position."""
    quats = torch.tensor([[1.0, 0.0, 0.0, 0.0]], dtype=torch.float64)
    scales = torch.full((1, 3), 0.008, dtype=torch.float64)
    opac, ones = torch.tensor([0.5], dtype=torch.float64), torch.ones(1, 3, dtype=torch.float64)
    cams = rig(1, 64)
    total = {}
    for shift in (0.0, 0.01):  # the rig looks at the origin: a pixel corner, then ~half a pixel off
        means = torch.tensor([[shift, 0.7 * shift, 0.0]], dtype=torch.float64)
        for name, eps, aa in (("tiny", 1e-6, False), ("classic", 0.3, False), ("antialiased", 0.3, True)):
            proj = project_gaussians(means, covariance_3d(quats, scales), cams.viewmats, cams.K, 64, 64, eps2d=eps)
            raw = proj.cov2d[0, 0] - eps * torch.eye(2, dtype=torch.float64)
            torch.testing.assert_close(proj.compensation[0, 0], (raw.det() / proj.cov2d[0, 0].det()).sqrt())
            out = rasterize_torch(means, quats, scales, opac, ones, cams.viewmats, cams.K, 64, 64, eps2d=eps,
                                  antialiased=aa)
            total[name, shift] = float(out["alpha"].sum())
        integral = 0.5 * 2 * math.pi * float(raw.det().sqrt())
        assert 0.3 < float(raw.det() ** 0.25) < 1.0  # a sub-pixel splat, where the dilation matters
        assert total["classic", shift] > 1.5 * integral
        assert abs(total["antialiased", shift] - integral) < 0.04 * integral
    assert abs(total["antialiased", 0.0] - total["antialiased", 0.01]) < 0.01 * total["antialiased", 0.0]
    assert abs(total["tiny", 0.0] - total["tiny", 0.01]) > 0.05 * total["tiny", 0.0]
    assert GaussianRenderer(backend="torch", antialiased=True).antialiased


@pytest.mark.gpu
@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
@pytest.mark.parametrize("antialiased", [False, True])
def test_cuda_torch_backend_matches_gsplat(antialiased):
    pytest.importorskip("gsplat")
    means, quats, scales, opac, colors = random_scene(2000, channels=3, dtype=torch.float32, seed=7, spread=0.3,
                                                      scale=(0.005, 0.03))
    dev = torch.device("cuda")
    means, quats, scales, opac, colors = (x.to(dev) for x in (means, quats, scales, opac, colors))
    cams = rig(3, 96, dtype=torch.float32).to(device=dev)
    ours = GaussianRenderer(backend="torch", alpha_max=0.999, antialiased=antialiased)(means, quats, scales, opac,
                                                                                     colors, cams)
    theirs = GaussianRenderer(backend="gsplat", antialiased=antialiased)(means, quats, scales, opac, colors, cams)
    assert ours["alpha"].max() > 0.9
    # gsplat's support is its axis-aligned 3.33σ box, ours the 3σ major-axis square: compare
    # with a tolerance that covers those faint tails.
    for k in ("colors", "alpha"):
        diff = (ours[k] - theirs[k]).abs()
        assert diff.mean() < 2e-3 and diff.max() < 0.05, (k, diff.mean().item(), diff.max().item())
    hit = (ours["alpha"] > 0.5) & (theirs["alpha"] > 0.5)
    assert ((ours["depth"] - theirs["depth"]).abs()[hit]).max() < 1e-2 * float(ours["depth"][hit].max())
