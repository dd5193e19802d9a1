import pytest
import torch

from moremouse.utils.paths import assets_dir

ROOT = assets_dir()
GDIR = ROOT / "other" / "google_mouse_pose_analysis" if ROOT else None
pytestmark = pytest.mark.assets("other/google_mouse_pose_analysis")


@pytest.fixture(scope="module")
def google():
    from moremouse.registry import build

    return build("body", "google")


def test_loads_in_canonical_frame_mm(google):
    assert (google.num_vertices, google.num_faces, google.num_joints) == (5208, 10407, 18)
    v = google.rest_vertices
    size = v.max(0).values - v.min(0).values
    assert 80 < size[1] < 100 and 25 < size[0] < 40 and 15 < size[2] < 25  # mm, a tailless adult mouse body
    J = dict(zip(google.joint_names, google.rest_joints))
    assert J["Head"][1] < J["TailBase"][1]  # head towards -y
    assert J["LeftHip"][0] > 0 > J["RightHip"][0]  # +x = left
    assert float(v[:, 2].min()) >= 0 and float(v[:, 2].min()) < 2  # on the floor
    assert torch.allclose(google.skin_weights.sum(1), torch.ones(5208), atol=1e-5)
    assert google.uvs.min() >= 0 and google.uvs.max() <= 1 and int(google.uv_faces.max()) < len(google.uvs)
    # outward winding: the mesh is nearly closed so its signed volume is positive
    tri = v[google.faces]
    vol = (tri[:, 0] * torch.cross(tri[:, 1], tri[:, 2], dim=-1)).sum() / 6
    assert vol > 0


def test_poses(google):
    p = google.rest_params(2)
    out = google(p)
    assert torch.allclose(out.vertices[0], google.rest_vertices, atol=1e-4)
    g = google.joint_groups()
    p.theta[1, g["leg_fl"][0], 0] = 0.7
    out = google(p)
    moved = (out.vertices[1] - google.rest_vertices).norm(dim=-1) > 1e-2
    assert moved.any() and (google.rest_vertices[moved, 0] > 0).float().mean() > 0.95  # left foreleg only
    assert out.keypoints.shape == (2, 22, 3) and out.keypoints[0, 2, 1] < -40  # nose at the front


def test_missing_file(tmp_path):
    from moremouse.body.google import GoogleMouse

    import os

    for f in GDIR.iterdir():
        if f.name != "bone_config_world.csv":
            os.symlink(f, tmp_path / f.name)
    with pytest.raises(FileNotFoundError, match="bone_config_world.csv"):
        GoogleMouse(model_dir=str(tmp_path))
    (tmp_path / "bone_config_world.csv").write_text("root,0,0,1,2\n")
    with pytest.raises(ValueError, match="name,id,parent"):
        GoogleMouse(model_dir=str(tmp_path))
