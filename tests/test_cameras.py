import math

import numpy as np
import pytest
import torch

from conftest import require_asset
from moremouse.cameras import (Cameras, dannce_like_rig, orthogonal_eval_rig, read_anipose_toml, read_cameras,
                               read_dannce_json, read_dannce_mat, sphere_rig)
from moremouse.cameras.camera import distort_normalized, undistort_normalized


def test_sphere_rig_geometry():
    cams = sphere_rig(64, resolution=100)
    assert len(cams) == 64
    c = cams.centers
    assert torch.allclose(c.norm(dim=-1), torch.full((64,), 2.22), atol=1e-5)
    # optical axes pass through the origin: origin projects to the principal point at depth 2.22
    uv, z = cams.project(torch.zeros(1, 3))
    assert torch.allclose(uv[:, 0], torch.full((64, 2), 50.0), atol=1e-3)
    assert torch.allclose(z[:, 0], torch.full((64,), 2.22), atol=1e-5)
    assert torch.allclose(cams.fov_y(), torch.full((64,), 29.86), atol=1e-4)
    # top-down and bottom-up views included
    assert (c[:, 2] > 2.21).any() and (c[:, 2] < -2.21).any()
    # two seeds give two different view sets
    assert not torch.allclose(sphere_rig(64, seed=1).centers, sphere_rig(64, seed=2).centers)


def test_eval_rig_views():
    cams = orthogonal_eval_rig(resolution=64)
    assert cams.names == ["front", "back", "left", "right"]
    c = cams.centers
    assert torch.allclose(c[0], torch.tensor([0.0, -2.22, 0.0]), atol=1e-5)  # mouse faces -y
    # 90 degrees apart in azimuth
    az = torch.atan2(c[:, 1], c[:, 0])
    d = torch.rad2deg((az[2] - az[0]).abs())
    assert abs(float(d) - 90.0) < 1e-3
    # image "up" is world +z on the equator
    uv, _ = cams.project(torch.tensor([[0.0, 0.0, 0.3]]))
    assert (uv[:, 0, 1] < 32).all()


def test_rotate_world_keeps_every_image():
    from scipy.spatial.transform import Rotation

    cams = sphere_rig(5, resolution=40)
    X = torch.randn(30, 3) * 0.3
    Q = torch.tensor(Rotation.random(random_state=1).as_matrix(), dtype=torch.float32)
    uv, z = cams.project(X)
    uv2, z2 = cams.rotate_world(Q).project(X @ Q.T)
    assert torch.allclose(uv, uv2, atol=1e-3) and torch.allclose(z, z2, atol=1e-5)
    # rotating by a camera's own rotation puts that camera at R = I, looking down +z
    c0 = cams[:1].rotate_world(cams.R[0])
    assert torch.allclose(c0.R[0], torch.eye(3), atol=1e-6)
    assert torch.allclose(c0.centers[0], torch.tensor([0.0, 0.0, -2.22]), atol=1e-5)


def test_distortion_roundtrip():
    g = torch.Generator().manual_seed(0)
    xy = (torch.rand(1, 100, 2, generator=g) - 0.5) * 0.6
    dist = torch.tensor([[-0.15, 0.9, -0.001, -0.004, -2.7]])
    back = undistort_normalized(distort_normalized(xy, dist), dist, iters=50)
    assert torch.allclose(back, xy, atol=1e-5)


def test_pixel_rays_hit_projected_points():
    cams = dannce_like_rig().resized(288, 256)
    cams.dist[:] = torch.tensor([-0.1, 0.05, 0.001, -0.002, 0.0])
    X = torch.tensor([[10.0, -20.0, 30.0], [0.0, 0.0, 15.0]])
    uv, z = cams.project(X)
    o, d = cams.pixel_rays(uv)
    # the point lies on its pixel's ray
    v = X[None] - o
    cross = torch.cross(v, d, dim=-1).norm(dim=-1)
    assert cross.max() < 1e-2  # mm


def test_save_load_roundtrip(tmp_path):
    cams = sphere_rig(5, resolution=32)
    cams.save(str(tmp_path / "c.json"))
    back = Cameras.load(str(tmp_path / "c.json"))
    assert torch.allclose(back.K, cams.K) and torch.allclose(back.R, cams.R) and back.names == cams.names
    assert not list(tmp_path.glob("*.tmp*"))


def test_bad_camera_files(tmp_path):
    with pytest.raises(FileNotFoundError, match="calibration file not found"):
        read_cameras(str(tmp_path / "missing.json"))
    bad = tmp_path / "bad.toml"
    bad.write_text("[cam_0]\nname='a'\n")
    with pytest.raises(ValueError, match="malformed anipose"):
        read_anipose_toml(str(bad))
    with pytest.raises(ValueError, match="unknown calibration format"):
        read_cameras(str(tmp_path / "x.yaml"))


def test_dannce_json_reproduces_labels():
    cam_path = require_asset("real/markerless_mouse_1/cameras.json")
    labels = np.load(require_asset("real/markerless_mouse_1/labels.npz"))
    cams = read_dannce_json(str(cam_path), dtype=torch.float64)
    X = torch.tensor(labels["keypoints3d_mm"], dtype=torch.float64).reshape(-1, 3)
    ok = torch.isfinite(X).all(-1)
    uv, z = cams.project(X[ok])
    ref = torch.tensor(labels["keypoints2d_px"], dtype=torch.float64)  # (81,6,22,2)
    ref = ref.permute(1, 0, 2, 3).reshape(6, -1, 2)[:, ok]
    assert (z > 0).all()
    err = (uv - ref).norm(dim=-1)
    assert err.max() < 1e-6, float(err.max())


def test_dannce_mat_matches_json():
    mat = read_dannce_mat(str(require_asset("real/markerless_mouse_1/label3d_dannce.mat")), dtype=torch.float64)
    js = read_dannce_json(str(require_asset("real/markerless_mouse_1/cameras.json")), dtype=torch.float64)
    for a in ("K", "R", "t", "dist"):
        assert torch.allclose(getattr(mat, a), getattr(js, a), atol=1e-9), a
    assert mat.names == js.names == [f"Camera{i}" for i in range(1, 7)]


def test_anipose_toml_reader():
    cams = read_anipose_toml(str(require_asset("real/sleap_min_session/calibration.toml")), dtype=torch.float64)
    assert len(cams) == 8 and (cams.width, cams.height) == (1280, 1024)
    # rotations are orthonormal, cameras see the arena centre (mean of camera-facing points) in front
    eye = torch.eye(3, dtype=torch.float64).expand(8, 3, 3)
    assert torch.allclose(cams.R @ cams.R.transpose(1, 2), eye, atol=1e-9)
    centre = cams.centers.mean(0, keepdim=True)
    _, z = cams.project(centre)
    assert (z > 0).all()
