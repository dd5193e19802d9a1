"""MeshRenderer vs an independent ray caster (trimesh), exact interpolation, gradients, edge cases."""

from __future__ import annotations

import numpy as np
import pytest
import torch
import trimesh

from moremouse.cameras import Cameras, look_at, sphere_rig
from moremouse.registry import build_from_cfg
from moremouse.render.mesh import MeshRenderer, rasterize, sample_texture


pytestmark = pytest.mark.usefixtures("one_thread")


def _mesh(kind: str) -> trimesh.Trimesh:
    if kind == "icosphere":
        return trimesh.creation.icosphere(subdivisions=3, radius=0.55)
    m = trimesh.creation.torus(major_radius=0.5, minor_radius=0.2, major_sections=32, minor_sections=16)
    m.apply_transform(trimesh.transformations.rotation_matrix(0.6, [1, 0, 0]))
    return m


def _cams(n: int = 2, res: int = 48) -> Cameras:
    return sphere_rig(n, resolution=res, include_poles=False, seed=0)


def _raycast_depth(mesh: trimesh.Trimesh, cams: Cameras):
    """(N,H,W) hit mask and camera-z depth by trimesh ray casting through pixel centres."""
    o, d = cams.pixel_rays()
    n, hw = o.shape[:2]
    mask, depth = np.zeros((n, hw), bool), np.zeros((n, hw))
    for i in range(n):
        loc, ray, _ = mesh.ray.intersects_location(o[i].numpy(), d[i].numpy(), multiple_hits=False)
        zc = (loc @ cams.R[i].numpy().astype(np.float64).T + cams.t[i].numpy())[:, 2]
        mask[i, ray], depth[i, ray] = True, zc
    shape = (n, cams.height, cams.width)
    return mask.reshape(shape), depth.reshape(shape)


@pytest.mark.parametrize("kind", ["icosphere", "torus"])
def test_depth_and_silhouette_match_ray_casting(kind):
    mesh, cams = _mesh(kind), _cams()
    out = MeshRenderer()(torch.tensor(mesh.vertices, dtype=torch.float32), torch.tensor(mesh.faces), cams)
    ref_mask, ref_depth = _raycast_depth(mesh, cams)
    mask = out["mask"][..., 0].numpy() > 0
    iou = (mask & ref_mask).sum() / (mask | ref_mask).sum()
    assert iou > 0.99, iou
    both = mask & ref_mask
    err = np.abs(out["depth"][..., 0].numpy()[both] - ref_depth[both])
    assert err.max() < 1e-4 * ref_depth[both].max(), err.max()
    assert torch.all(out["depth"][..., 0][~torch.from_numpy(mask)] == 0)
    assert torch.all((out["face_id"] >= 0) == torch.from_numpy(mask))


def test_linear_attribute_interpolation_is_exact():
    """Perspective-correct barycentrics reproduce any affine function of position exactly."""
    mesh, cams = _mesh("torus"), _cams(2, 48)
    V = torch.tensor(mesh.vertices, dtype=torch.float64)
    A = torch.tensor([[0.3, -1.2, 0.5], [2.0, 0.1, -0.7]], dtype=torch.float64)
    attr = V @ A.T + torch.tensor([0.25, -0.5], dtype=torch.float64)
    out = MeshRenderer(soft_silhouette=False)(V, torch.tensor(mesh.faces), cams.to(dtype=torch.float64),
                                              attributes={"lin": attr, "pos": V})
    m = out["mask"][..., 0] > 0
    o, d = cams.to(dtype=torch.float64).pixel_rays()
    dz = torch.einsum("nij,npj->npi", cams.R.double(), d)[..., 2]  # camera z of the unit ray
    X = o + d * (out["depth"].reshape(len(cams), -1) / dz)[..., None]  # surface point of each pixel
    X = X.reshape(*m.shape, 3)
    # 1e-6: the rig's float32 rotations are orthonormal only to ~1e-7, so rays and projection differ
    assert torch.allclose(out["pos"][m], X[m], atol=1e-6)
    assert torch.allclose(out["lin"][m], X[m] @ A.T + torch.tensor([0.25, -0.5], dtype=torch.float64), atol=1e-6)
    # and exactly (to double rounding) against the mesh's own vertices: pos = attr-consistent
    assert torch.allclose(out["lin"][m], out["pos"][m] @ A.T + torch.tensor([0.25, -0.5], dtype=torch.float64),
                          atol=1e-12)
    b = out["bary"][m]
    assert torch.allclose(b.sum(-1), torch.ones_like(b[:, 0])) and bool((b > -1e-6).all())


def _tiny_scene():
    cams = Cameras(torch.tensor([[[14.0, 0, 6], [0, 14.0, 6], [0, 0, 1]]], dtype=torch.float64),
                   torch.eye(3, dtype=torch.float64)[None], torch.tensor([[0.0, 0.0, 3.0]], dtype=torch.float64),
                   12, 12)
    V = torch.tensor([[-0.61, -0.47, 0.1], [0.53, -0.38, -0.05], [0.07, 0.58, 0.2], [0.8, 0.5, 0.3]],
                     dtype=torch.float64, requires_grad=True)
    F = torch.tensor([[0, 1, 2], [1, 3, 2]])
    C = torch.tensor([[1.0, 0.2, 0.1], [0.1, 0.9, 0.3], [0.2, 0.3, 0.8], [0.5, 0.5, 0.5]],
                     dtype=torch.float64, requires_grad=True)
    return cams, V, F, C


def test_gradcheck_soft_path():
    cams, V, F, C = _tiny_scene()
    r = MeshRenderer(soft_sigma=0.7, background=(0.3, 0.3, 0.3))

    def fn(v, c):
        out = r(v, F, cams, vertex_colors=c, attributes={"emb": c[:, :2]})
        return torch.cat([out["rgb"].flatten(), out["alpha"].flatten(), out["depth"].flatten(),
                          out["emb"].flatten(), out["normal"].flatten()])

    # fast mode: random projections of the Jacobian, one backward instead of one per output pixel
    assert torch.autograd.gradcheck(fn, (V, C), eps=1e-6, atol=1e-5, rtol=1e-3, fast_mode=True)
    assert torch.autograd.gradcheck(lambda v: r(v, F, cams)["alpha"][0, 2:10, 2:10].flatten(), (V,),
                                    eps=1e-6, atol=1e-5, rtol=1e-3)
    alpha = r(V, F, cams)["alpha"]
    assert 0 < float(((alpha > 0.02) & (alpha < 0.98)).sum())  # there is a soft band at all


def test_soft_alpha_gradient_grows_the_silhouette():
    """d(sum alpha)/d(scale) > 0: coverage gradients push silhouette edges outwards."""
    cams, V, F, _ = _tiny_scene()
    s = torch.ones((), dtype=torch.float64, requires_grad=True)
    out = MeshRenderer(soft_sigma=0.5)(V.detach() * s, F, cams)
    out["alpha"].sum().backward()
    assert float(s.grad) > 0
    hard = MeshRenderer(soft_silhouette=False)(V.detach() * s, F, cams)
    assert torch.equal(hard["alpha"], hard["mask"])


def test_near_plane_faces_are_dropped_without_nans():
    mesh = _mesh("icosphere")
    R, t = look_at(torch.tensor([[0.0, -0.7, 0.0]]), torch.zeros(3))  # camera inside the sphere shell
    K = torch.tensor([[[40.0, 0, 32], [0, 40.0, 32], [0, 0, 1]]])
    # strong distortion: vertices near/behind the camera project to huge or non-finite pixels
    cams = Cameras(K, R, t, 64, 64, torch.tensor([[0.3, 0.1, 0.0, 0.0, 0.05]]), near=0.05)
    V = torch.tensor(mesh.vertices, dtype=torch.float32, requires_grad=True)
    out = MeshRenderer()(V, torch.tensor(mesh.faces), cams, vertex_colors=V)
    for k, v in out.items():
        assert torch.isfinite(v.float()).all(), k
    (out["rgb"].sum() + out["alpha"].sum()).backward()
    assert torch.isfinite(V.grad).all()
    z = out["depth"][out["mask"] > 0]
    assert z.numel() > 0 and bool((z >= 0.05).all())


def test_per_camera_meshes_texture_and_normals():
    mesh, cams = _mesh("icosphere"), _cams(2, 40)
    V = torch.tensor(mesh.vertices, dtype=torch.float32)
    Vn = torch.stack([V, V + torch.tensor([0.2, 0.0, 0.0])])
    r = MeshRenderer(background=1.0)
    shared = r(V, torch.tensor(mesh.faces), cams)
    per = r(Vn, torch.tensor(mesh.faces), cams)
    assert torch.equal(per["mask"][0], shared["mask"][0]) and not torch.equal(per["mask"][1], shared["mask"][1])
    # a constant texture renders its colour wherever alpha = 1; background where empty
    tex = torch.tensor([0.2, 0.6, 0.4]).expand(8, 8, 3)
    uv = torch.rand(V.shape[0], 2, generator=torch.Generator().manual_seed(0))
    out = r(V, torch.tensor(mesh.faces), cams, uvs=uv, uv_faces=torch.tensor(mesh.faces), texture=tex)
    full, empty = out["alpha"][..., 0] == 1, out["alpha"][..., 0] == 0
    assert torch.allclose(out["rgb"][full], tex[0, 0].expand(int(full.sum()), 3), atol=1e-6)
    assert torch.allclose(out["rgb"][empty], torch.ones(int(empty.sum()), 3))
    # outward normals of a sphere face the camera; smooth and face normals agree roughly
    m = out["mask"][..., 0] > 0
    to_cam = torch.nn.functional.normalize(cams.centers[:, None, None, :] - 0.0, dim=-1).expand_as(out["normal"])
    assert float((out["normal"][m] * to_cam[m]).sum(-1).min()) > 0
    assert float((out["normal"][m] * out["face_normal"][m]).sum(-1).min()) > 0.95


def test_texture_lookup_v_up():
    tex = torch.tensor([[[1.0, 0, 0]], [[0, 0, 1.0]]])  # row 0 (top) red, row 1 blue
    c = sample_texture(tex, torch.tensor([[0.5, 0.9], [0.5, 0.1]]))
    assert torch.allclose(c, torch.tensor([[1.0, 0, 0], [0, 0, 1.0]]))


def test_tiling_and_chunking_do_not_change_the_result():
    mesh, cams = _mesh("torus"), _cams(2, 50)
    xy, z = cams.project(torch.tensor(mesh.vertices, dtype=torch.float32))
    F = torch.tensor(mesh.faces)
    a = rasterize(xy, z, F, 50, 50, tile_size=8, faces_per_chunk=100000)
    b = rasterize(xy, z, F, 50, 50, tile_size=32, faces_per_chunk=7)
    assert torch.equal(a.face_id, b.face_id) and torch.allclose(a.depth, b.depth)


def test_distortion_moves_the_silhouette():
    mesh, cams = _mesh("icosphere"), _cams(1, 64)
    dcams = Cameras(cams.K, cams.R, cams.t, 64, 64, torch.tensor([[-0.4, 0.0, 0.0, 0.0, 0.0]]))
    V, F = torch.tensor(mesh.vertices, dtype=torch.float32), torch.tensor(mesh.faces)
    plain, barrel = MeshRenderer()(V, F, cams)["mask"].sum(), MeshRenderer()(V, F, dcams)["mask"].sum()
    assert barrel < plain  # barrel distortion shrinks the off-centre image
    assert MeshRenderer(distort=False)(V, F, dcams)["mask"].sum() == plain


def test_config_and_bad_input():
    from omegaconf import OmegaConf

    from moremouse.utils.paths import Path

    cfg = OmegaConf.load(Path(__file__).resolve().parents[1] / "src/moremouse/configs/renderer/mesh.yaml")
    r = build_from_cfg("renderer", cfg)
    assert isinstance(r, MeshRenderer) and r.tile_size == cfg.tile_size
    cams = _cams(1, 16)
    with pytest.raises(ValueError, match="vertices"):
        r(torch.zeros(5, 2), torch.zeros(1, 3, dtype=torch.long), cams)
    with pytest.raises(ValueError, match="faces"):
        r(torch.zeros(5, 3), torch.tensor([[0, 1, 7]]), cams)
    with pytest.raises(ValueError, match="soft_sigma"):
        MeshRenderer(soft_sigma=0)


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA GPU")
def test_cuda_matches_cpu():
    mesh, cams = _mesh("torus"), _cams(2, 64)
    V = torch.tensor(mesh.vertices, dtype=torch.float32)
    F = torch.tensor(mesh.faces)
    cpu = MeshRenderer()(V, F, cams, vertex_colors=V)
    Vg = V.cuda().requires_grad_(True)
    gpu = MeshRenderer()(Vg, F.cuda(), cams.to("cuda"), vertex_colors=Vg)
    (gpu["rgb"].sum() + gpu["alpha"].sum()).backward()
    assert torch.isfinite(Vg.grad).all()
    agree = (gpu["face_id"].cpu() == cpu["face_id"]).float().mean()
    assert agree > 0.995  # float32 GEMMs differ slightly, so rare edge pixels may flip
    assert float((gpu["alpha"].cpu() - cpu["alpha"]).abs().mean()) < 1e-2
    assert float((gpu["depth"].cpu() - cpu["depth"]).abs().mean()) < 1e-2
