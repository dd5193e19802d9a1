"""Visual hull of an analytic sphere seen by a synthetic rig."""

from __future__ import annotations

import math

import pytest
import torch

from moremouse.cameras import sphere_rig
from moremouse.metrics import carve_visual_hull, hull_iou, hull_mesh, mask_iou, render_hull_masks

CENTER = torch.tensor([0.05, -0.03, 0.02])
RADIUS = 0.35
LO, HI = [-0.5] * 3, [0.5] * 3
RES = 96  # voxel 0.0104 ≈ 0.87 px at the sphere


def sphere_masks(cams):
    """(N,H,W) exact silhouettes: does the ray through each pixel centre hit the sphere?"""
    o, d = cams.pixel_rays()
    oc = o - CENTER
    b = (oc * d).sum(-1)
    disc = b * b - ((oc * oc).sum(-1) - RADIUS ** 2)
    return (disc >= 0).reshape(len(cams), cams.height, cams.width)


@pytest.fixture(scope="module")
def scene():
    cams = sphere_rig(8, resolution=96)
    masks = sphere_masks(cams)
    return cams, masks, carve_visual_hull(masks, cams, LO, HI, resolution=RES)


def test_hull_contains_sphere_and_volume(scene):
    cams, masks, hull = scene
    c = hull.centers()
    r = (c - CENTER).norm(dim=-1)
    occ = hull.occupancy.reshape(-1)
    # margin: half a voxel diagonal + about one pixel footprint at the sphere (mask sampled at pixel centres)
    margin = 0.5 * math.sqrt(3) / RES + 2.22 / float(cams.K[0, 0, 0])
    assert occ[r < RADIUS - margin].all()
    g = torch.Generator().manual_seed(0)
    pts = torch.randn(4000, 3, generator=g)
    pts = CENTER + pts / pts.norm(dim=-1, keepdim=True) * (RADIUS - 2 * margin) * torch.rand(4000, 1, generator=g) ** (1 / 3)
    assert hull.contains(pts).all()
    ratio = hull.volume / (4 / 3 * math.pi * RADIUS ** 3)
    # measured 1.025 for these 8 views at 96³ (the hull over-covers between the views)
    assert 1.0 <= ratio < 1.06, ratio


def test_rendered_hull_matches_input_masks(scene):
    cams, masks, hull = scene
    rendered = render_hull_masks(hull, cams)
    assert rendered.shape == masks.shape and rendered.dtype == torch.bool
    iou = mask_iou(rendered, masks)
    assert (iou >= 0.95).all(), iou  # measured min 0.980
    # the paper's metric: a prediction equal to the GT masks scores the same, a cropped one much less
    shrunk = torch.zeros_like(masks)
    shrunk[:, 24:72, 24:72] = masks[:, 24:72, 24:72]
    assert torch.allclose(hull_iou(masks[..., None].float(), hull, cams), iou)
    assert (mask_iou(shrunk, rendered) < iou - 0.1).all()
    # views not used for carving, at another resolution, also see a sphere-like silhouette
    novel = sphere_rig(4, resolution=64, seed=3, jitter=0.2)
    assert (mask_iou(render_hull_masks(hull, novel), sphere_masks(novel)) > 0.9).all()


def test_min_views_and_outside(scene):
    cams, masks, _ = scene
    res = 48  # semantics only: a coarse grid keeps this test cheap
    hull = carve_visual_hull(masks, cams, LO, HI, resolution=res)
    loose = carve_visual_hull(masks, cams, LO, HI, resolution=res, min_views=len(cams) - 1)
    assert loose.volume > hull.volume and (loose.occupancy | ~hull.occupancy).all()
    shifted = sphere_rig(8, resolution=96)
    shifted.K[0, 0, 2] += 40.0  # view 0 sees the sphere half out of frame
    m2 = sphere_masks(shifted)
    carve = carve_visual_hull(m2, shifted, LO, HI, resolution=res, outside="carve")
    keep = carve_visual_hull(m2, shifted, LO, HI, resolution=res, outside="keep")
    assert carve.volume < 0.9 * hull.volume
    assert keep.volume >= 0.99 * hull.volume
    with pytest.raises(ValueError, match="masks must be"):
        carve_visual_hull(masks[:, :10], cams, LO, HI)
    with pytest.raises(ValueError, match="min_views"):
        carve_visual_hull(masks, cams, LO, HI, min_views=9)
    with pytest.raises(ValueError, match="hi > lo"):
        carve_visual_hull(masks, cams, HI, LO)


def test_hull_mesh(scene):
    _, _, hull = scene
    mesh = hull_mesh(hull)
    assert mesh.is_watertight
    assert abs(mesh.volume) == pytest.approx(hull.volume, rel=0.05)
    ext = mesh.bounds
    assert (ext[0] > torch.tensor(LO).numpy() - 1e-6).all() and (ext[1] < torch.tensor(HI).numpy() + 1e-6).all()
    assert ext[1][0] - ext[0][0] == pytest.approx(2 * RADIUS, abs=0.05)
