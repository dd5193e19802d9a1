import os
import shutil

import numpy as np
import pytest
import torch

from moremouse.utils.paths import assets_dir

ROOT = assets_dir()
MODEL = ROOT / "mammal_mouse" if ROOT else None
pytestmark = pytest.mark.assets("mammal_mouse")
TEXTURE = "real/markerless_mouse_1/frame0_mammal/mammal_uv_texture_512_from_real_frames.png"


@pytest.fixture(scope="module")
def mammal():
    from moremouse.body.mammal import MammalMouse

    return MammalMouse(model_dir=str(MODEL))


@pytest.fixture(scope="module")
def mammal_small():
    from moremouse.registry import build

    return build("body", "mammal", model_dir=str(MODEL), drop_mouth_interior=True)


def test_counts(mammal):
    assert (mammal.num_vertices, mammal.num_faces, mammal.num_joints) == (14522, 28800, 140)
    assert mammal.num_bone_params == 21 and len(mammal.keypoint_names) == 22
    assert mammal.uvs.shape == (15399, 2) and mammal.uv_faces.shape == (28800, 3)
    assert torch.allclose(mammal.skin_weights.sum(1), torch.ones(14522), atol=1e-5)


def test_rest_reproduces_t_pose_joints_and_mesh(mammal):
    m = mammal.double()
    try:
        out = m(m.rest_params(1))
        assert np.abs(out.joints[0].numpy() - m.t_pose_joints).max() < 1e-5  # mm
        assert (out.vertices[0] - m.rest_vertices).abs().max() < 1e-5
        span = m.rest_vertices[:, 1].max() - m.rest_vertices[:, 1].min()
        assert 120 < float(span) < 150  # mm: snout to tail tip ≈ 13.7 cm
        nose = out.keypoints[0, 2]
        assert nose[1] < -40  # head towards -y
    finally:
        mammal.float()


def test_bending_skull_moves_only_head(mammal):
    names = mammal.joint_names
    skull = names.index("skull")
    p = mammal.rest_params(1)
    p.theta[0, skull] = p.theta[0, skull] + torch.tensor([0.4, 0.0, 0.3])
    out = mammal(p)
    moved = (out.vertices[0] - mammal.rest_vertices).norm(dim=-1) > 1e-3
    sub = [skull]
    for j in range(skull + 1, mammal.num_joints):
        if int(mammal.parents[j]) in sub:
            sub.append(j)
    head_w = mammal.skin_weights[:, sub].sum(1)
    assert moved.sum() > 500 and (head_w[moved] > 0).all()
    assert float(mammal.rest_vertices[moved, 1].max()) < -10  # all moved vertices are in the head (mm)


def test_bones_chest_and_gradients(mammal):
    p = mammal.rest_params(1)
    p.bone_lengths.requires_grad_(True)
    p.theta.requires_grad_(True)
    p.rotation.requires_grad_(True)
    out = mammal(p)
    (out.keypoints[0, 2, 1] + out.vertices[0, :, 0].pow(2).mean() + out.joints[0, 61].sum()).backward()
    assert p.bone_lengths.grad[0, :20].abs().sum() > 0 and p.theta.grad.abs().sum() > 0
    assert p.bone_lengths.grad[0, 20].abs() > 0  # chest deformer reaches the chest vertices
    assert p.rotation.grad.abs().sum() > 0


def test_drop_mouth_interior(mammal_small):
    m = mammal_small
    assert m.num_vertices == 13060
    f = m.faces
    assert int(f.min()) >= 0 and int(f.max()) == 13059 and len(torch.unique(f)) == 13060
    assert int(m.uv_faces.max()) < m.uvs.shape[0] and m.uv_faces.shape == f.shape
    out = m(m.rest_params(1))
    assert out.vertices.shape == (1, 13060, 3) and torch.isfinite(out.keypoints).all()


def _copy_model(tmp_path):
    dst = tmp_path / "mammal"
    (dst / "mouse_txt").mkdir(parents=True)
    for f in (MODEL / "mouse_txt").iterdir():
        os.symlink(f, dst / "mouse_txt" / f.name)
    os.symlink(MODEL / "keypoint22_mapper.json", dst / "keypoint22_mapper.json")
    return dst


def test_missing_and_malformed_files(tmp_path):
    from moremouse.body.mammal import MammalMouse

    d = _copy_model(tmp_path)
    (d / "mouse_txt" / "parents.txt").unlink()
    with pytest.raises(FileNotFoundError, match="parents.txt"):
        MammalMouse(model_dir=str(d))
    shutil.rmtree(d)
    d = _copy_model(tmp_path)
    v = d / "mouse_txt" / "init_joint_trans.pkl"
    data = v.read_bytes()
    v.unlink()
    v.write_bytes(data[: len(data) // 2])
    with pytest.raises(ValueError, match="init_joint_trans.pkl"):
        MammalMouse(model_dir=str(d))
    t = d / "mouse_txt" / "t_pose_joints.txt"
    rows = t.read_text().splitlines()
    t.unlink()
    t.write_text("\n".join(rows[:50]) + "\n")
    with pytest.raises(ValueError, match="parents.txt|t_pose_joints"):
        MammalMouse(model_dir=str(d))
    with pytest.raises(FileNotFoundError, match="not found"):
        MammalMouse(model_dir=str(tmp_path / "nope"))


@pytest.mark.assets(TEXTURE)
def test_texture_path(tmp_path):
    from moremouse.body.mammal import MammalMouse

    tex = ROOT / TEXTURE
    m = MammalMouse(model_dir=str(MODEL), drop_mouth_interior=True, texture_path=str(tex))
    assert m.texture.shape[-1] == 3 and m.texture.shape[0] == 512 and 0 <= float(m.texture.min())
    bad = tmp_path / "bad.png"
    bad.write_bytes(b"not an image")
    with pytest.raises(ValueError, match="bad.png"):
        MammalMouse(model_dir=str(MODEL), texture_path=str(bad))
