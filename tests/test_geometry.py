"""Tet grid, differentiable marching tets and coarse-to-fine isosurface extraction (moremouse.geometry)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from moremouse.geometry import (chamfer_distance, extract_isosurface, grid_edges, marching_tets, tet_edges,
                                tet_grid, tet_volumes)
from moremouse.geometry import tetgrid as tetgrid_mod
from moremouse.utils import paths

pytestmark = pytest.mark.usefixtures("one_thread")


@pytest.fixture(autouse=True)
def tmp_cache(tmp_path, monkeypatch):
    """Every test writes its tet grids into its own cache folder."""
    monkeypatch.setenv(paths.CACHE_ENV, str(tmp_path / "cache"))
    return tmp_path / "cache"


def area_volume(verts, faces):
    """Surface area and signed enclosed volume (> 0 for outward winding) of verts (M,3), faces (F,3)."""
    v = np.asarray(verts, dtype=np.float64)
    f = np.asarray(faces)
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    area = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1).sum()
    return float(area), float((a * np.cross(b, c)).sum() / 6.0)


def directed_edge_counts(faces):
    """(#directed edges seen twice or more, #undirected edges not in exactly 2 faces)."""
    f = np.asarray(faces)
    d = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    _, dcount = np.unique(d, axis=0, return_counts=True)
    _, ucount = np.unique(np.sort(d, 1), axis=0, return_counts=True)
    return int((dcount > 1).sum()), int((ucount != 2).sum())


# ----------------------------------------------------------------------------------------- tet grid

@pytest.mark.parametrize("res,bound", [(1, 1.0), (2, 0.7), (5, 1.3)])
def test_grid_sizes_orientation_volume(res, bound):
    verts, tets = tet_grid(res, bound)
    assert verts.shape == ((res + 1) ** 3, 3) and tets.shape == (6 * res ** 3, 4) and tets.dtype == torch.long
    assert verts.dtype == torch.float32 and float(verts.abs().max()) == pytest.approx(bound)
    vol = tet_volumes(verts.double(), tets)
    assert bool((vol > 0).all())
    assert float(vol.sum()) == pytest.approx((2 * bound) ** 3, rel=1e-6)
    assert float(vol.min()) == pytest.approx(float(vol.max()), rel=1e-5)  # Kuhn tets all have volume h³/6


def test_grid_is_conforming():
    res = 4
    verts, tets = tet_grid(res)
    faces = tets[:, [[1, 2, 3], [0, 2, 3], [0, 1, 3], [0, 1, 2]]].reshape(-1, 3).sort(1).values
    uniq, count = torch.unique(faces, dim=0, return_counts=True)
    assert int(count.max()) == 2
    once = uniq[count == 1]  # faces of one tet only must lie in a face plane of the cube
    same_plane = torch.zeros(len(once), dtype=torch.bool)
    for axis in range(3):
        for side in (-1.0, 1.0):
            same_plane |= (verts[once][:, :, axis] == side).all(1)
    assert bool(same_plane.all())
    assert len(once) == 6 * 2 * res * res  # 2 triangles per boundary square


def test_grid_edges_and_exact_float64():
    verts, tets = tet_grid(3, dtype=torch.float64)
    e = grid_edges(3)  # grouped by direction; tet_edges is sorted
    assert torch.equal(e[torch.argsort(e[:, 0] * len(verts) + e[:, 1])], tet_edges(tets, len(verts)))
    lin = torch.from_numpy(np.linspace(-1.0, 1.0, 4))  # computed in float64, not cast from float32
    assert torch.equal(torch.unique(verts[:, 0]), lin)
    assert torch.equal(verts[1], torch.tensor([-1.0, -1.0, lin[1].item()], dtype=torch.float64))


def test_grid_cache_roundtrip_and_corruption(tmp_cache, monkeypatch):
    v0, t0 = tet_grid(3)
    files = list((tmp_cache / "tetgrid").glob("*.npz"))
    assert [f.name for f in files] == [f"tetgrid_v{tetgrid_mod.CACHE_VERSION}_r3.npz"]
    assert not [p for p in (tmp_cache / "tetgrid").iterdir() if p.name.startswith(".")]  # temp file renamed

    real_build = tetgrid_mod._build_tets
    monkeypatch.setattr(tetgrid_mod, "_build_tets", lambda r: pytest.fail("cache was not used"))
    v1, t1 = tet_grid(3)
    assert torch.equal(v0, v1) and torch.equal(t0, t1)

    monkeypatch.setattr(tetgrid_mod, "_build_tets", real_build)
    files[0].write_bytes(b"not a zip file")
    v2, t2 = tet_grid(3)
    assert torch.equal(t0, t2) and torch.equal(v0, v2)
    np.savez(files[0], verts=np.zeros((5, 3), np.float32), tets=np.zeros((2, 4), np.int32))  # wrong shapes
    assert torch.equal(tet_grid(3)[1], t0)
    with np.load(files[0], allow_pickle=False) as z:  # rewritten valid
        assert z["tets"].shape == (6 * 27, 4)


# ---------------------------------------------------------------------------------- marching tets

def sphere_sdf(verts, r=0.6):
    """Inside-positive SDF of a sphere: verts (N,3) -> (N,)."""
    return r - verts.norm(dim=1)


@pytest.mark.parametrize("res", [32, 48])
def test_marching_tets_sphere(res):
    """Errors seen: res 32: area -0.28 %, volume -0.54 %; res 48: -0.12 %, -0.24 % (limit 3 %)."""
    r = 0.6
    verts, tets = tet_grid(res)
    sdf = sphere_sdf(verts, r)
    out = marching_tets(verts, sdf, tets)
    v, f = out.verts.numpy(), out.faces.numpy()
    assert v.shape[1] == 3 and f.shape[1] == 3 and len(f) > 0 and out.faces.dtype == torch.long
    assert directed_edge_counts(f) == (0, 0)  # watertight and consistently wound
    area, vol = area_volume(v, f)
    assert vol > 0  # outward
    assert abs(area / (4 * math.pi * r * r) - 1) < 0.03
    assert abs(vol / (4 / 3 * math.pi * r ** 3) - 1) < 0.03
    h = 2.0 / res
    assert np.abs(np.linalg.norm(v, axis=1) - r).max() < h * h  # linear interpolation of the exact SDF
    assert len(np.unique(np.sort(f, 1), axis=0)) == len(f)  # no duplicate faces
    assert (f[:, 0] != f[:, 1]).all() and (f[:, 1] != f[:, 2]).all() and (f[:, 0] != f[:, 2]).all()
    assert len(np.unique(v.round(7), axis=0)) == len(v)  # one vertex per crossing edge
    e = out.edge_vertices
    assert bool((sdf[e[:, 0]] > 0).all()) and bool((sdf[e[:, 1]] <= 0).all())
    assert len(torch.unique(e, dim=0)) == len(e)
    assert bool(((out.edge_weights >= 0) & (out.edge_weights <= 1)).all())
    assert out.face_tets.shape == (len(f),)


def test_marching_tets_deformed_grid_stays_closed():
    res = 16
    verts, tets = tet_grid(res)
    g = torch.Generator().manual_seed(0)
    verts = verts + 0.2 * (2.0 / res) * (torch.rand(verts.shape, generator=g) - 0.5)  # tets stay positive
    assert bool((tet_volumes(verts, tets) > 0).all())
    sdf = 0.5 - (verts * torch.tensor([1.0, 1.6, 1.2])).norm(dim=1) + 0.05 * torch.sin(9 * verts[:, 0])
    out = marching_tets(verts, sdf, tets)
    assert directed_edge_counts(out.faces.numpy()) == (0, 0)
    assert area_volume(out.verts.numpy(), out.faces.numpy())[1] > 0


@pytest.mark.parametrize("value", [-1.0, 0.0, 2.0])
def test_marching_tets_empty_and_full(value):
    verts, tets = tet_grid(4)
    verts = verts.clone().requires_grad_()
    sdf = torch.full((len(verts),), value, requires_grad=True)
    out = marching_tets(verts, sdf, tets)
    assert out.verts.shape == (0, 3) and out.faces.shape == (0, 3) and out.edge_vertices.shape == (0, 2)
    out.verts.sum().backward()  # still attached to the graph: a training step does not crash
    assert verts.grad is not None and float(verts.grad.abs().sum()) == 0


def test_marching_tets_exact_zeros():
    """sdf exactly 0 on many vertices (cube of half-size 0.5 on a grid with 0.25 spacing): 0 is outside."""
    verts, tets = tet_grid(8, dtype=torch.float64)
    sdf = (0.5 - verts.abs().amax(1)).requires_grad_()
    assert int((sdf == 0).sum()) > 0
    out = marching_tets(verts, sdf, tets)
    assert bool(torch.isfinite(out.verts).all())
    assert directed_edge_counts(out.faces.numpy()) == (0, 0)
    area, vol = area_volume(out.verts.detach().numpy(), out.faces.numpy())
    # inside = the 5³ grid points with |x|∞ <= 0.25; crossing points land on the zero vertices of the
    # |x|∞ = 0.5 shell, except where a triangle cuts a corner of that cube
    assert 0.5 ** 3 < vol <= 1.0 + 1e-12 and 0 < area <= 6.0 + 1e-12
    out.verts.sum().backward()
    assert bool(torch.isfinite(sdf.grad).all())


def _tiny_problem():
    verts, tets = tet_grid(2, dtype=torch.float64)
    g = torch.Generator().manual_seed(3)
    mag = 0.3 + 0.7 * torch.rand(len(verts), generator=g, dtype=torch.float64)
    sign = torch.where(verts.norm(dim=1) < 0.9, 1.0, -1.0).to(torch.float64)
    sign[torch.randperm(len(verts), generator=g)[:4]] *= -1  # some irregular topology
    verts = verts + 0.1 * torch.rand(verts.shape, generator=g, dtype=torch.float64)
    return verts, sign * mag, tets


def test_marching_tets_gradcheck():
    verts, sdf, tets = _tiny_problem()
    n_faces = len(marching_tets(verts, sdf, tets).faces)
    assert n_faces > 4
    verts.requires_grad_()
    sdf.requires_grad_()
    assert torch.autograd.gradcheck(lambda v, s: marching_tets(v, s, tets).verts, (verts, sdf), eps=1e-6, atol=1e-6)


def test_volume_gradient_sign_and_translation():
    verts, tets = tet_grid(12, dtype=torch.float64)
    sdf = sphere_sdf(verts, 0.55).requires_grad_()
    out = marching_tets(verts, sdf, tets)
    a, b, c = (out.verts[out.faces[:, k]] for k in range(3))
    vol = (a * torch.cross(b, c, dim=-1)).sum() / 6
    vol.backward()
    assert float(sdf.grad.sum()) > 0 and float(sdf.grad.min()) > -1e-12  # more sdf = more inside
    with torch.no_grad():
        grown = marching_tets(verts, sdf + 0.01, tets)
        moved = marching_tets(verts + torch.tensor([0.1, -0.2, 0.05], dtype=torch.float64), sdf, tets)
    assert area_volume(grown.verts.numpy(), grown.faces.numpy())[1] > float(vol.detach())
    assert torch.allclose(moved.verts, out.verts.detach() + torch.tensor([0.1, -0.2, 0.05], dtype=torch.float64))


@pytest.mark.gpu
@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
def test_marching_tets_cuda_matches_cpu():
    verts, tets = tet_grid(16)
    sdf = sphere_sdf(verts)
    cpu = marching_tets(verts, sdf, tets)
    gpu = marching_tets(verts.cuda(), sdf.cuda(), tets.cuda())
    assert torch.equal(cpu.faces, gpu.faces.cpu()) and torch.allclose(cpu.verts, gpu.verts.cpu(), atol=1e-6)


# ----------------------------------------------------------------------------------- extraction

def sphere_density(points, r=0.6):
    """Density-like field, > 0 inside a sphere: points (N,3) -> (N,)."""
    return 1.0 - (points.norm(dim=1) / r) ** 2


def test_extract_sphere_coarse_to_fine_matches_dense():
    """res 96, coarse 24: area -0.05 %, volume -0.09 %; coarse-to-fine queries ~23 % of the points."""
    r, res = 0.6, 96
    seen = []

    def query(p):
        assert p.dtype == torch.float32 and p.shape[1] == 3 and not torch.is_grad_enabled()
        seen.append(len(p))
        return sphere_density(p, r)

    vd, fd, sd = extract_isosurface(query, res, level=0.0, bound=1.0, coarse=None, chunk=100000)
    assert max(seen) <= 100000 and sd["points_queried"] == res ** 3 and sd["fraction"] == 1.0
    vc, fc, sc = extract_isosurface(query, res, level=0.0, bound=1.0, coarse=24, chunk=100000)
    assert sc["points_queried"] < 0.4 * res ** 3 and sc["fraction"] == sc["points_queried"] / res ** 3
    assert not sc["empty"] and sc["query_seconds"] >= 0 and sc["mc_seconds"] >= 0
    assert vc.dtype == np.float32 and fc.dtype == np.int64
    assert abs(len(vc) - len(vd)) <= 0.001 * len(vd)
    assert chamfer_distance(vd, vc)[1] < 0.5 * 2.0 / (res - 1)  # Hausdorff < half a fine cell
    area, vol = area_volume(vc, fc)
    assert vol > 0
    assert abs(area / (4 * math.pi * r * r) - 1) < 0.02 and abs(vol / (4 / 3 * math.pi * r ** 3) - 1) < 0.02
    assert directed_edge_counts(fc) == (0, 0)


def test_extract_inside_less_sdf():
    """inside="less": a negative-inside SDF gives the same outward-wound sphere."""
    v, f, _ = extract_isosurface(lambda p: p.norm(dim=1) - 0.5, 48, level=0.0, bound=1.0, coarse=16,
                                 inside="less")
    area, vol = area_volume(v, f)
    assert vol == pytest.approx(4 / 3 * math.pi * 0.125, rel=0.02)


def capped_cylinder(radius, axis, centre=(0.013, -0.021, 0.007), half_length=0.7):
    d = torch.tensor(axis, dtype=torch.float32)
    d, c = d / d.norm(), torch.tensor(centre)

    def query(p):
        v = p - c
        t = v @ d
        dist = (v - t[:, None] * d).norm(dim=1)
        return torch.minimum(1 - (dist / radius) ** 2, 1 - (t / half_length) ** 2)

    return query


def test_extract_thin_cylinder_survives_coarse_pass():
    """Fine 128 (cell 0.0157), coarse 32 (cell 0.0645); radius 0.03 = 0.47 coarse cells, 1.9 fine cells."""
    q = capped_cylinder(0.03, (1.0, 0.3, 0.2))
    vd, fd, _ = extract_isosurface(q, 128, level=0.0, bound=1.0, coarse=None)
    vc, fc, _ = extract_isosurface(q, 128, level=0.0, bound=1.0, coarse=32, dilate=1)
    v0, _, _ = extract_isosurface(q, 128, level=0.0, bound=1.0, coarse=32, dilate=0)
    assert len(vc) == len(vd) and chamfer_distance(vd, vc)[1] < 0.5 * 2 / 127
    assert len(v0) < len(vd)  # without the dilation pieces are lost
    assert area_volume(vc, fc)[0] == pytest.approx(area_volume(vd, fd)[0], rel=1e-6)


def test_extract_margin_recovers_missed_thin_part():
    """Radius 0.025, parallel to x between the coarse samples: no coarse sample is inside."""
    q = capped_cylinder(0.025, (1.0, 0.0, 0.0))
    vd, _, _ = extract_isosurface(q, 128, level=0.0, bound=1.0, coarse=None)
    _, _, lost = extract_isosurface(q, 128, level=0.0, bound=1.0, coarse=32)
    assert lost["empty"] and "coarse" in lost["reason"]
    vm, _, sm = extract_isosurface(q, 128, level=0.0, bound=1.0, coarse=32, margin=0.5)
    assert len(vm) == len(vd) and chamfer_distance(vd, vm)[0] == 0.0 and sm["fraction"] < 0.1


@pytest.mark.parametrize("coarse", [None, 8])
@pytest.mark.parametrize("value", [-1.0, 1.0])
def test_extract_empty_and_full(coarse, value):
    v, f, s = extract_isosurface(lambda p: torch.full((len(p),), value), 24, level=0.0, bound=1.0, coarse=coarse)
    assert v.shape == (0, 3) and f.shape == (0, 3) and s["empty"] and s["reason"]
    assert ("outside" if value < 0 else "inside") in s["reason"]


def test_extract_rejects_bad_arguments():
    with pytest.raises(ValueError, match="inside"):
        extract_isosurface(sphere_density, 16, level=0.0, bound=1.0, inside="above")
    with pytest.raises(ValueError, match="one value per point"):
        extract_isosurface(lambda p: p, 16, level=0.0, bound=1.0, coarse=None)
