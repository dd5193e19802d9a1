import math

import numpy as np
import pytest
import torch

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


MOUSE1 = "real/markerless_mouse_1"
ANIPOSE = "real/sleap_min_session/calibration.toml"


@pytest.mark.assets(f"{MOUSE1}/cameras.json", f"{MOUSE1}/labels.npz")
def test_dannce_json_reproduces_labels(assets_root):
    cam_path = assets_root / MOUSE1 / "cameras.json"
    labels = np.load(assets_root / MOUSE1 / "labels.npz")
    cams = read_dannce_json(str(cam_path), dtype=torch.float64)
    X = torch.tensor(labels["keypoints3d_mm"], dtype=torch.float64).reshape(-1, 3)
    ok = torch.isfinite(X).all(-1)
    uv, z = cams.project(X[ok])
    ref = torch.tensor(labels["keypoints2d_px"], dtype=torch.float64)  # (81,6,22,2)
    ref = ref.permute(1, 0, 2, 3).reshape(6, -1, 2)[:, ok]
    assert (z > 0).all()
    err = (uv - ref).norm(dim=-1)
    assert err.max() < 1e-6, float(err.max())


@pytest.mark.assets(f"{MOUSE1}/label3d_dannce.mat", f"{MOUSE1}/cameras.json")
def test_dannce_mat_matches_json(assets_root):
    mat = read_dannce_mat(str(assets_root / MOUSE1 / "label3d_dannce.mat"), dtype=torch.float64)
    js = read_dannce_json(str(assets_root / MOUSE1 / "cameras.json"), dtype=torch.float64)
    for a in ("K", "R", "t", "dist"):
        assert torch.allclose(getattr(mat, a), getattr(js, a), atol=1e-9), a
    assert mat.names == js.names == [f"Camera{i}" for i in range(1, 7)]


@pytest.mark.assets(ANIPOSE)
def test_anipose_toml_reader(assets_root):
    cams = read_anipose_toml(str(assets_root / ANIPOSE), dtype=torch.float64)
    assert len(cams) == 8 and (cams.width, cams.height) == (1280, 1024)
    # rotations are orthonormal, cameras see the arena centre (mean of camera-facing points) in front
    eye = torch.eye(3, dtype=torch.float64).expand(8, 3, 3)
    assert torch.allclose(cams.R @ cams.R.transpose(1, 2), eye, atol=1e-9)
    centre = cams.centers.mean(0, keepdim=True)
    _, z = cams.project(centre)
    assert (z > 0).all()


# -- calibrations are checked where they are read (issue #22 items 1, 2) -------------------------------
def _spoil(cams, what):
    """A copy of ``cams`` with camera 1 broken: ``nan_K``, ``singular_K``, ``inf_t``, ``not_rotation``."""
    K, R, t = cams.K.clone(), cams.R.clone(), cams.t.clone()
    if what == "nan_K":
        K[1, 0, 0] = float("nan")
    elif what == "singular_K":
        K[1, 2, 2] = 0.0  # last row 0: det 0, focal lengths still > 0
    elif what == "inf_t":
        t[1, 2] = float("inf")
    elif what == "not_rotation":
        R[1] = R[1] * 2.0
    return Cameras(K, R, t, cams.width, cams.height, cams.dist, list(cams.names))


def _dannce_json(cams, path):
    import json

    entries = [{"name": n, "K_matlab": cams.K[i].T.tolist(), "r_matlab": cams.R[i].T.tolist(),
                "t": cams.t[i].tolist(), "RDistort": [0.0, 0.0], "TDistort": [0.0, 0.0]}
               for i, n in enumerate(cams.names)]
    path.write_text(json.dumps({"cameras": entries}))  # json writes NaN / Infinity as Python reads them
    return path


def _anipose_toml(cams, path):
    def arr(x):
        return "[" + ", ".join(("nan" if math.isnan(v) else ("inf" if math.isinf(v) else repr(v)))
                               if not isinstance(v, list) else arr(v) for v in x) + "]"

    lines = []
    for i, n in enumerate(cams.names):
        rvec = _rotvec(cams.R[i].double().numpy())
        lines += [f"[cam_{i}]", f"name = '{n}'", f"size = [{cams.width}, {cams.height}]",
                  f"matrix = {arr(cams.K[i].tolist())}", "distortions = [0.0, 0.0, 0.0, 0.0, 0.0]",
                  f"rotation = {arr(rvec.tolist())}", f"translation = {arr(cams.t[i].tolist())}", ""]
    path.write_text("\n".join(lines))
    return path


def _rotvec(R):
    from scipy.spatial.transform import Rotation

    return Rotation.from_matrix(R).as_rotvec()


@pytest.mark.parametrize("what, message", [("nan_K", "K is not finite"), ("singular_K", "K is singular"),
                                           ("inf_t", "t is not finite"), ("not_rotation", "R is not a rotation")])
@pytest.mark.parametrize("fmt", ["moremouse", "dannce_json", "dannce_mat", "anipose"])
def test_bad_calibrations_are_refused_by_every_reader(tmp_path, what, message, fmt):
    from moremouse.errors import InputError

    good = dannce_like_rig(num_cameras=3)
    bad = _spoil(good, what)
    if fmt == "anipose" and what == "not_rotation":
        pytest.skip("anipose stores a rotation vector: its R is a rotation by construction")
    if fmt == "moremouse":
        path = tmp_path / "cameras.json"
        bad.save(str(path))
    elif fmt == "dannce_json":
        path = _dannce_json(bad, tmp_path / "dannce.json")
    elif fmt == "dannce_mat":
        import scipy.io

        dtype = [("K", "O"), ("r", "O"), ("t", "O"), ("RDistort", "O"), ("TDistort", "O")]
        params = np.empty((len(bad), 1), dtype=object)
        for i in range(len(bad)):
            s = np.empty((1, 1), dtype=dtype)
            s[0, 0] = (bad.K[i].T.double().numpy(), bad.R[i].T.double().numpy(), bad.t[i].double().numpy()[None],
                       np.zeros((1, 2)), np.zeros((1, 2)))
            params[i, 0] = s
        path = tmp_path / "label3d_dannce.mat"
        scipy.io.savemat(path, {"params": params, "camnames": np.array([[n] for n in bad.names], dtype=object)})
    else:
        path = _anipose_toml(bad, tmp_path / "calibration.toml")
    with pytest.raises(InputError, match=message) as info:
        read_cameras(str(path), size=(good.width, good.height))
    line = str(info.value)
    assert "\n" not in line and str(path) in line and repr(bad.names[1]) in line  # the file and the camera
    # the same file with good cameras reads (the check refuses only what is broken)
    if fmt == "moremouse":
        good.save(str(path))
    elif fmt == "dannce_json":
        _dannce_json(good, path)
    elif fmt == "anipose":
        _anipose_toml(good, path)
    else:
        return
    assert len(read_cameras(str(path), size=(good.width, good.height))) == 3


REAL_CALIBRATIONS = (f"{MOUSE1}/label3d_dannce.mat", f"{MOUSE1}/cameras.json", ANIPOSE)


@pytest.mark.assets(*REAL_CALIBRATIONS)
def test_real_calibrations_pass_the_check(assets_root):
    from moremouse.cameras import check_calibration

    for rel in REAL_CALIBRATIONS:
        cams = read_cameras(str(assets_root / rel))
        assert check_calibration(cams, rel) is cams
