"""plugins/moremouse-upstream: the upstream adapters install like the example plug-in, register and
pass the registry contract, fail without their dependencies with one line naming what is missing,
are listed with their status; the shared placement helper maps an input-view-frame mesh onto the
scene-frame mesh; the canonical-frame yaw search finds a known yaw; triposr_official runs end to
end through the in-framework model with a random state dict carrying the official key names."""

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest
import torch

ROOT = Path(__file__).resolve().parents[1]
PLUGIN = ROOT / "plugins" / "moremouse-upstream"
KEYS = ("triposr_official", "triplane_gs_official", "lgm", "instantmesh", "fauna3d", "trellis")
sys.path.insert(0, str(PLUGIN / "src"))  # the pure helpers are tested in-process from the source tree


@pytest.fixture(scope="module")
def upstream_site(tmp_path_factory):
    from conftest import pip_install_target

    return pip_install_target(PLUGIN, tmp_path_factory.mktemp("site"), "pip install of the upstream plugin")


def _run(code: str, site, tmp_path) -> str:
    """``code`` in a fresh interpreter that sees the installed plug-in, with an empty upstream dir."""
    import os

    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(site), os.environ.get("PYTHONPATH", "")]),
               MOREMOUSE_UPSTREAM_DIR=str(tmp_path / "none"), HF_HUB_CACHE=str(tmp_path / "hf"))
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env)
    assert out.returncode == 0, out.stderr[-3000:]
    return out.stdout


def test_every_key_registered_with_contract_and_missing_dependency_errors(upstream_site, tmp_path):
    code = (
        "import json; from moremouse.registry import REGISTRY; from moremouse.contracts import contract_problem\n"
        "from moremouse.baselines.contract_check import check_missing_weights\n"
        f"keys = {list(KEYS)!r}; t = REGISTRY.entries('baseline')['baseline']; res = {{}}\n"
        "assert not REGISTRY.plugin_failures, REGISTRY.plugin_failures\n"
        "for k in keys:\n"
        "    e = t[k]; rep = check_missing_weights(lambda: REGISTRY.build('baseline', k), raise_on_failure=False)\n"
        "    res[k] = {'origin': e.origin, 'contract': contract_problem('baseline', e.obj), 'ok': rep.ok,\n"
        "              'error': rep.notes.get('error', ''), 'status': e.obj.status()}\n"
        "print(json.dumps(res))")
    res = json.loads(_run(code, upstream_site, tmp_path).strip().splitlines()[-1])
    for k in KEYS:
        r = res[k]
        assert r["origin"] == "plugin:moremouse-upstream" and r["contract"] is None, (k, r)
        assert r["ok"], (k, r)  # one MoReMouseError line saying what to install / where the weights go
        assert r["error"].startswith(f"UpstreamUnavailableError: baseline {k!r} cannot run here: missing"), r
        assert r["status"].startswith("missing: "), r
    assert "CUDA" in res["lgm"]["error"] and "package" in res["lgm"]["error"]
    assert "model_fp16.safetensors" in res["lgm"]["error"] and str(tmp_path / "none" / "lgm") in res["lgm"]["error"]
    assert "CUDA" not in res["triposr_official"]["error"]  # pure PyTorch: runs on the CPU
    assert "huggingface-cli download stabilityai/TripoSR" in res["triposr_official"]["error"]


def test_listing_shows_status(upstream_site, tmp_path):
    code = ("import inspect; from moremouse.cli.list_components import main; main(['baseline']); "
            "from moremouse.registry import REGISTRY; print('DOC', REGISTRY.find('baseline', 'lgm').__doc__.splitlines()[0])")
    out = _run(code, upstream_site, tmp_path)
    lines = {ln.split("\t")[0]: ln.split("\t") for ln in out.splitlines() if "\t" in ln}
    for k in KEYS:
        assert lines[k][1] == "plugin:moremouse-upstream" and lines[k][2].startswith("missing: "), lines[k]
    assert lines["template"] == ["template", "builtin"]  # built-ins without status() are unchanged
    assert lines["triposr_official"][2] == "missing: weights TripoSR model.ckpt", lines["triposr_official"]
    assert "CUDA" in lines["lgm"][2] and "packages core, mvdream" in lines["lgm"][2], lines["lgm"]
    assert "never run here" in out.split("DOC", 1)[1]  # the full listing shows this summary line


def test_status_with_weights_present_names_only_what_is_left(tmp_path):
    from moremouse_upstream.methods import TripoSROfficial

    ckpt = tmp_path / "model.ckpt"
    ckpt.write_bytes(b"")  # presence is what status checks; loading is the mapping's job
    have_mapping = (ROOT / "src" / "moremouse" / "models" / "triposr_weights.py").exists()
    assert TripoSROfficial.status(weights=str(ckpt)) == ("available" if have_mapping else
                                                         "missing: module moremouse.models.triposr_weights")
    assert TripoSROfficial.status(weights=str(tmp_path / "absent.ckpt")).endswith("weights TripoSR model.ckpt")


def _scene():
    """A small asymmetric mesh (scene frame, mouse-sized), a preprocessed input camera (zoomed and
    off-centre principal point) and three target cameras."""
    from moremouse.cameras import orthogonal_eval_rig, sphere_rig

    n_lat, n_lon = 8, 12  # a latitude-longitude sphere (poles + rings), built here to keep the test light
    lat = torch.linspace(0, math.pi, n_lat + 1)[1:-1]
    lon = torch.arange(n_lon) * (2 * math.pi / n_lon)
    ring = torch.stack([torch.sin(lat)[:, None] * torch.cos(lon), torch.sin(lat)[:, None] * torch.sin(lon),
                        torch.cos(lat)[:, None].expand(-1, n_lon)], -1).reshape(-1, 3)
    v = torch.cat([torch.tensor([[0.0, 0.0, 1.0]]), ring, torch.tensor([[0.0, 0.0, -1.0]])])
    idx = lambda i, j: 1 + i * n_lon + j % n_lon  # noqa: E731
    faces = [[0, idx(0, j), idx(0, j + 1)] for j in range(n_lon)]
    faces += [[len(v) - 1, idx(n_lat - 2, j + 1), idx(n_lat - 2, j)] for j in range(n_lon)]
    for i in range(n_lat - 2):
        for j in range(n_lon):
            faces += [[idx(i, j), idx(i + 1, j), idx(i + 1, j + 1)], [idx(i, j), idx(i + 1, j + 1), idx(i, j + 1)]]
    f = torch.tensor(faces, dtype=torch.long)
    v = v * torch.tensor([0.12, 0.3, 0.1])
    v[:, 0] += 0.08 * (v[:, 1] > 0.1).float()  # a bent "head": no mirror symmetry
    inp = sphere_rig(num_views=7, resolution=48)[[5]]
    K = inp.K.clone()
    K[0, :2, :] *= 1.3  # preprocessing zoom and shift: A · K
    K[0, 0, 2] += 3.0
    K[0, 1, 2] -= 2.0
    from moremouse.cameras import Cameras

    inp = Cameras(K, inp.R, inp.t, 48, 48, None, ["in"], inp.near, inp.far)
    return v, f, inp, orthogonal_eval_rig(resolution=48)[[0, 2, 3]]


def _render(v, f, cams):
    from moremouse.registry import build

    return build("renderer", "mesh")(v, f, cams, vertex_colors=(v - v.min(0).values) * 2, background=(1, 1, 1))


def test_placement_of_an_input_view_mesh_matches_the_scene_mesh():
    """Exact case: the upstream image is ours with the upstream intrinsics (B = K_up · K_in⁻¹), and the
    upstream mesh is written down by hand in TripoSR's frame (the scene mesh in our input camera,
    depth-normalised to TripoSR's 1.9, turned into TripoSR's axes); placed and rendered it equals the
    scene-frame render in every target camera."""
    from moremouse_upstream.alignment import look_at_view, place

    v, f, inp, targets = _scene()
    view = look_at_view((1.9, 0.0, 0.0), (0.0, 0.0, 1.0), 40.0, 64)
    B = view.K @ torch.linalg.inv(inp.K[0])
    z0 = float(inp.t[0, 2])
    Xc = v @ inp.R[0].T + inp.t[0]  # our input-camera frame
    v_up = (Xc * (1.9 / z0) - view.t) @ view.R  # hand-derived: same camera-frame points in TripoSR's frame
    p = place(view, B, inp)
    assert torch.allclose(p.points(v_up), v, atol=1e-5)
    a, b = _render(p.points(v_up), f, targets), _render(v, f, targets)
    assert (a["alpha"] - b["alpha"]).abs().max() < 1e-3 and (a["rgb"] - b["rgb"]).abs().max() < 1e-3
    assert b["alpha"].sum() > 100  # the mouse is in view
    assert torch.allclose(p.inverse_points(p.points(v_up)), v_up, atol=1e-5)


def test_placement_general_image_map_keeps_the_input_view_projection():
    """General case: the method re-fits our image (its own size, foreground fraction and centring via
    preprocess_input: zoom and a principal point far off the object). Every vertex of the placed mesh,
    seen by the upstream camera and mapped back through B⁻¹, must land where our input camera sees the
    scene mesh: within 0.1 px at 48 px (measured 0.03) when the upstream focal length matches ours
    after B; with the axis-parallel (weak-perspective) variant the error is several times larger.
    With another FoV the method's own perspective differs from the photo's, which no similarity
    undoes (LGM's 49.1° here: ~4 px max, ~0.9 px mean; STATUS.md)."""
    from moremouse.data.preprocess import preprocess_input
    from moremouse_upstream.alignment import look_at_view, place

    v, f, inp, _ = _scene()
    ours = _render(v, f, inp)
    _, _, B = preprocess_input(ours["rgb"][0], ours["alpha"][0], fraction=0.8, out_size=(40, 40), apply_mask=True)
    fov = math.degrees(2 * math.atan(20 / (float(B[0, 0]) * float(inp.K[0, 0, 0]))))  # K_eq focal = ours
    view = look_at_view((0.0, 0.0, 1.5), (0.0, 1.0, 0.0), fov, 40)  # LGM's pose convention at 40 px
    uv_ours = inp.project(v)[0][0]
    errs = {}
    for off_axis in (True, False):
        p = place(view, B, inp, off_axis=off_axis)
        v_up = p.inverse_points(v)
        assert torch.allclose(p.points(v_up), v, atol=1e-5)
        uv_up = view.cameras().project(v_up)[0][0]
        back = torch.cat([uv_up, torch.ones(len(v), 1)], -1) @ torch.linalg.inv(B).T  # upstream px -> ours
        errs[off_axis] = float((back[:, :2] - uv_ours).norm(dim=-1).max())
    assert errs[True] < 0.1 and errs[False] > 3 * errs[True], errs


def test_gaussian_placement_rotates_and_scales_covariances():
    from moremouse.geometry.rotations import matrix_to_quat
    from moremouse.render.gaussians import covariance_3d
    from moremouse_upstream.alignment import Placement

    g = torch.Generator().manual_seed(0)
    q = torch.nn.functional.normalize(torch.randn(5, 4, generator=g), dim=-1)
    s = torch.rand(5, 3, generator=g) * 0.1 + 0.01
    Rp = torch.linalg.qr(torch.randn(3, 3, generator=g))[0]
    Rp = Rp * torch.sign(torch.det(Rp))
    p = Placement(1.7, Rp, torch.tensor([0.1, -0.2, 0.3]))
    out = p.gaussians(torch.zeros(5, 3), q, s)
    want = 1.7 ** 2 * Rp @ covariance_3d(q, s) @ Rp.T
    assert torch.allclose(covariance_3d(out["quats"], out["scales"]), want, atol=1e-5)
    assert torch.allclose(covariance_3d(matrix_to_quat(Rp)[None], torch.ones(1, 3)), torch.eye(3)[None], atol=1e-5)


def test_input_conversion_and_output_rendering_helpers():
    """What every adapter shares: the input re-fitted to the method's size / fraction / background,
    and placed upstream Gaussians / meshes rendered by the project's renderers (shapes, coverage)."""
    from moremouse_upstream.alignment import Placement
    from moremouse_upstream.base import render_gaussians, render_mesh
    from moremouse_upstream.methods import LGMMethod, TrellisMethod

    v, f, inp, targets = _scene()
    ours = _render(v, f, inp)
    for cls in (LGMMethod, TrellisMethod):
        m = cls.__new__(cls)  # the conversion needs no upstream code
        img, mask, B = m.upstream_input(ours["rgb"][0], ours["alpha"][0])
        assert img.shape == (cls.INPUT_SIZE, cls.INPUT_SIZE, 3) and mask.shape[:2] == img.shape[:2]
        ys, xs = torch.nonzero(mask[..., 0] > 0.5, as_tuple=True)
        extent = max(int(ys.max() - ys.min()), int(xs.max() - xs.min())) + 1
        assert abs(extent / cls.INPUT_SIZE - cls.FRACTION) < 0.06, (cls.key, extent)
        assert torch.allclose(img[0, 0], torch.tensor(cls.BACKGROUND)), (cls.key, img[0, 0])
    p = Placement(1.0, torch.eye(3), torch.zeros(3))
    out = render_mesh(v, f, torch.full((len(v), 3), 0.2), targets, p)
    assert out["rgb"].shape == (3, 48, 48, 3) and out["mask"].shape == (3, 48, 48, 1)
    assert torch.equal(out["mesh"]["vertices"], v) and out["mask"].amax() > 0.99
    g = render_gaussians(v, torch.tensor([[1.0, 0, 0, 0]]).expand(len(v), 4), torch.full((len(v), 3), 0.03),
                         torch.full((len(v),), 0.9), torch.full((len(v), 3), 0.2), targets, p)
    fg = g["mask"][..., 0] > 0.95  # composited over white: rgb = 0.2 · alpha + (1 - alpha)
    assert g["rgb"].shape == (3, 48, 48, 3) and fg.sum() > 100, fg.sum()
    assert torch.allclose(g["rgb"][fg], torch.tensor(0.2), atol=0.05)
    assert torch.allclose(g["gaussians"]["means"], v) and g["gaussians"]["opacities"].shape == (len(v),)


def test_canonical_yaw_search_recovers_a_known_yaw():
    """A mesh given in a canonical z-up frame, turned by a known yaw into the scene: the silhouette
    search finds it (grid 15°, hard silhouettes at 32 px), undoes the size, and the placement renders the
    scene mesh's silhouettes in three other views."""
    from moremouse_upstream.canonical import search_yaw

    v, f, inp, targets = _scene()
    yaw = math.radians(60.0)
    Rz = torch.tensor([[math.cos(yaw), -math.sin(yaw), 0.0], [math.sin(yaw), math.cos(yaw), 0.0], [0.0, 0.0, 1.0]])
    v_can = (v @ Rz) * 2.5  # canonical frame: unrotated and at another scale (TRELLIS normalises size)
    mask = _render(v, f, inp)["alpha"][0]

    from moremouse.registry import build

    hard = build("renderer", "mesh", soft_silhouette=False)

    def silhouette(p, cams):
        return hard(p.points(v_can), f, cams)["alpha"]

    p, _, score = search_yaw(silhouette, mask, inp, steps=24, resolution=32)
    assert score > 0.85, score
    m1, m2 = silhouette(p, targets)[..., 0] > 0.5, _render(v, f, targets)["alpha"][..., 0] > 0.5
    iou = float((m1 & m2).sum()) / float((m1 | m2).sum())
    assert iou > 0.9, iou  # the other views agree too (measured 0.97): the yaw, not only the input silhouette
    assert abs(p.scale * 2.5 - 1) < 0.05, p.scale  # the canonical size normalisation is undone (measured 0.402)


@pytest.mark.slow
def test_triposr_official_runs_end_to_end_with_official_key_names(tmp_path):
    """The official-weight path, on configs/model/triposr_tiny.yaml with a random state dict under the
    official key names: builds, loads strictly, predicts into target cameras and passes the contract."""
    pytest.importorskip("moremouse.models.triposr_weights", reason="model=triposr's weight mapping not in this tree")
    tiny_cfg = ROOT / "src" / "moremouse" / "configs" / "model" / "triposr_tiny.yaml"
    if not tiny_cfg.exists():
        pytest.skip("configs/model/triposr_tiny.yaml not in this tree")
    pytest.importorskip("test_triposr", reason="tests/test_triposr.py (model=triposr's helpers) not in this tree")
    from test_triposr import TINY, _model_cfg, _random_official

    from moremouse.baselines.contract_check import check_method
    from moremouse_upstream.methods import TripoSROfficial

    torch.save(_random_official(TINY), tmp_path / "model.ckpt")
    from moremouse.baselines.contract_check import default_calls

    m = TripoSROfficial(weights=str(tmp_path / "model.ckpt"), model=_model_cfg("triposr_tiny"), device="cpu")
    report = check_method(m, default_calls(sizes=((16, 16), (14, 10))), cuda=False, check_no_input_camera=True)
    assert report.ok, report
