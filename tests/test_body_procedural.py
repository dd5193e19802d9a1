import numpy as np
import pytest
import torch
import trimesh

from moremouse.body import MOUSE22_NAMES, PoseParams
from moremouse.registry import build


@pytest.fixture(scope="module")
def mouse():
    return build("body", "procedural")  # cached in the user cache after the first build


def test_mesh_is_watertight_and_sized(mouse):
    assert 5000 <= mouse.num_vertices <= 15000
    m = trimesh.Trimesh(mouse.rest_vertices.numpy(), mouse.faces.numpy(), process=False)
    assert m.is_watertight and m.volume > 0
    assert mouse.uv_faces.shape == mouse.faces.shape and int(mouse.uv_faces.max()) < mouse.uvs.shape[0]
    assert mouse.uvs.min() >= 0 and mouse.uvs.max() <= 1
    tex = mouse.texture
    assert tex.shape[-1] == 3 and 0 <= tex.min() and tex.max() <= 1
    # sample the texture at each face's UV centroid: the torso is near-black, the tail pinkish
    H = tex.shape[0]
    c = mouse.uvs[mouse.uv_faces].mean(1)
    rgb = tex[((1 - c[:, 1]) * H).long().clamp(0, H - 1), (c[:, 0] * H).long().clamp(0, H - 1)]
    w = mouse.skin_weights[mouse.faces].mean(1)
    g = mouse.joint_groups()
    torso = w[:, g["root"] + g["spine"]].sum(1) > 0.9
    tail = w[:, g["tail"]].sum(1) > 0.9
    assert rgb[torso].mean() < 0.12 and rgb[tail][:, 0].mean() > 0.4


def test_skeleton_weights_scale_orientation(mouse):
    assert mouse.num_joints >= 30
    g = mouse.joint_groups()
    assert len(g["tail"]) >= 10 and all(k in g for k in ("spine", "head", "leg_fl", "leg_fr", "leg_hl", "leg_hr"))
    w = mouse.skin_weights
    assert torch.allclose(w.sum(1), torch.ones(mouse.num_vertices), atol=1e-5) and (w >= 0).all()
    J = dict(zip(mouse.joint_names, mouse.rest_joints))
    nose, tail0, tip = J["snout_end"], J["tail_0"], J["tail_11"]
    assert nose[1] < -40 and tail0[1] > 30  # head towards -y
    assert 85 <= float(tail0[1] - nose[1]) <= 105 and 70 <= float(tip[1] - tail0[1]) <= 90  # mm
    assert J["ear_tip_l"][0] > 0 and J["fore_paw_l"][0] > 0  # +x is the animal's left
    assert abs(float(mouse.rest_vertices[:, 2].min())) < 1.0  # paws touch z = 0
    assert mouse.keypoint_names == list(MOUSE22_NAMES)


def test_rest_pose_and_posing(mouse):
    p = mouse.rest_params(2)
    out = mouse(p)
    assert torch.allclose(out.vertices[0], mouse.rest_vertices, atol=1e-4)
    assert out.keypoints.shape == (2, 22, 3)
    g = mouse.joint_groups()
    p.theta[1, g["tail"][0], 0] = 0.6  # lift the tail
    out = mouse(p)
    moved = (out.vertices[1] - mouse.rest_vertices).norm(dim=-1) > 1e-3
    tail_w = mouse.skin_weights[:, g["tail"]].sum(1)
    assert moved.any() and (tail_w[moved] > 0).all()  # only vertices skinned to the tail move
    # bone lengths: longer spine pushes the nose forward
    q = mouse.rest_params(1)
    q.bone_lengths[0, 0] = 2.0
    assert mouse(q).keypoints[0, 2, 1] < out.keypoints[0, 2, 1] - 1.0


def test_gradients_and_global(mouse):
    p = mouse.rest_params(1)
    for f in ("theta", "bone_lengths", "rotation", "translation", "scale"):
        getattr(p, f).requires_grad_(True)
    p.rotation.data[:] = torch.tensor([0.1, 0.2, 0.3])
    out = mouse(p)
    out.vertices.pow(2).mean().backward()
    for f in ("theta", "bone_lengths", "rotation", "translation", "scale"):
        assert getattr(p, f).grad is not None and getattr(p, f).grad.abs().sum() > 0, f
    # global: V = s R V_lbs + t
    q = mouse.rest_params(1)
    q.translation[:] = torch.tensor([1.0, 2.0, 3.0])
    q.scale[:] = 2.0
    assert torch.allclose(mouse(q).vertices[0], 2 * mouse.rest_vertices + torch.tensor([1.0, 2, 3]), atol=1e-3)


def test_deterministic_and_cached(mouse):
    again = build("body", "procedural")
    assert torch.equal(again.rest_vertices, mouse.rest_vertices) and torch.equal(again.texture, mouse.texture)
    with pytest.raises(ValueError, match="resolution"):
        build("body", "procedural", resolution=-1)


def test_cache_is_atomic_and_recovers(tmp_path, monkeypatch):
    monkeypatch.setenv("MOREMOUSE_CACHE", str(tmp_path))
    coarse = build("body", "procedural", resolution=2.5, smooth_iters=2)
    files = list((tmp_path / "body").glob("procedural_*.npz"))
    assert len(files) == 1 and not list((tmp_path / "body").glob(".*"))  # no temp files left
    files[0].write_bytes(b"truncated")
    again = build("body", "procedural", resolution=2.5, smooth_iters=2)
    assert torch.equal(again.rest_vertices, coarse.rest_vertices)
    assert coarse.num_vertices < 5000  # resolution scales the mesh
    t = build("body", "procedural", target_vertices=3000, smooth_iters=2, use_cache=False)
    assert 2000 < t.num_vertices < 4500
