"""Baseline ``silhouette_fit``: the body's rest shape fitted to the input mask (issue #12)."""

from __future__ import annotations

import math

import pytest
import torch

from moremouse.baselines.silhouette_fit_core import JointAngles, PosedTemplate, place
from moremouse.cameras import PAPER_FOV_DEG, Cameras, look_at
from moremouse.cameras.rigs import intrinsics_from_fov
from moremouse.errors import ConfigError, InputError
from moremouse.geometry.rotations import axis_angle_to_matrix

pytestmark = pytest.mark.usefixtures("one_thread")

SCENE = dict(body={"name": "procedural"}, source={"name": "mesh_body", "center": "centroid"},
             renderer={"name": "mesh", "soft_silhouette": False})
CHEAP = dict(steps=[4, 2, 2], num_yaws=2, keep=[1, 1])  # plumbing tests: the fit itself is not judged


def _cams(dirs, res):
    c = 2.22 * torch.nn.functional.normalize(torch.tensor(dirs, dtype=torch.float32), dim=-1)
    R, t = look_at(c)
    return Cameras(intrinsics_from_fov(PAPER_FOV_DEG, res, res, len(dirs)), R, t, res, res)


def _iou(a, b):
    a, b = a[..., 0] > 0.5, b[..., 0] > 0.5
    return (a & b).flatten(1).sum(1).double() / (a | b).flatten(1).sum(1).clamp_min(1).double()


@pytest.fixture(scope="module")
def method():
    """Defaults but a 60-step final stage (30 by default): IoU 0.94 instead of 0.91 on this scene,
    a margin over the 0.9 bar against float differences between machines."""
    from moremouse.baselines.silhouette_fit import SilhouetteFitBaseline

    return SilhouetteFitBaseline(**SCENE, steps=[40, 20, 60])


@pytest.fixture(scope="module")
def cheap():
    from moremouse.baselines.silhouette_fit import SilhouetteFitBaseline

    return SilhouetteFitBaseline(**SCENE, **CHEAP)


@pytest.fixture(scope="module")
def scene(method):
    """A known pose: rotated 130° (+ tilt), translated, scaled 1.05, spine / neck / tail bent; its
    render in an oblique camera, preprocessed like an evaluation input, and 4 other views."""
    from moremouse.data.preprocess import preprocess_input, transform_intrinsics

    target = torch.tensor([[0.3, 0.4], [0.2, 0.3], [0.3, 0.9]])  # (pitch, yaw) of spine, neck, tail
    u = torch.zeros(1, *method.angles.shape, requires_grad=True)
    opt = torch.optim.Adam([u], lr=0.1)
    for _ in range(200):  # invert the bounded angle map
        loss = (method.angles.angles(u)[0] - target).pow(2).sum()
        opt.zero_grad()
        loss.backward()
        opt.step()
    with torch.no_grad():
        R = axis_angle_to_matrix(torch.tensor([[0.1, -0.15, math.radians(130)]]))
        X = place(method.full.vertices(method.angles.theta(u)), R, torch.tensor([[0.05, -0.04, 0.03]]),
                  torch.tensor([[math.log(1.05)]]))[0]
        cam = _cams([[1.0, 0.6, 0.7]], 128)
        full = method._render(X, cam)
        rgb, mask, A = preprocess_input(full["rgb"][0], full["mask"][0], out_size=(64, 64))
        input_camera = Cameras(transform_intrinsics(cam.K, A[None]), cam.R, cam.t, 64, 64)
        targets = _cams([[-1, 0.3, 0.2], [0.2, -1, 0.4], [0.0, 0.1, 1.0], [1, 0, 0]], 64)
        truth = method._render(X, targets)
    return dict(rgb=rgb, mask=mask, input_camera=input_camera, targets=targets, truth=truth)


def test_fit_recovers_the_silhouette_and_beats_the_rest_template(method, scene):
    from moremouse.baselines.template import TemplateBaseline

    with torch.no_grad():  # as moremouse-eval calls it
        out = method.predict(scene["rgb"], scene["mask"], scene["targets"], input_camera=scene["input_camera"])
        rest = TemplateBaseline(**SCENE).predict(scene["rgb"], scene["mask"], scene["targets"])
    assert float(out["fit_iou"]) >= 0.9 and method.last_fit.iou == pytest.approx(float(out["fit_iou"]))
    fit_iou, rest_iou = _iou(out["mask"], scene["truth"]["mask"]), _iou(rest["mask"], scene["truth"]["mask"])
    assert float(fit_iou.mean()) > float(rest_iou.mean()) + 0.15, (fit_iou, rest_iou)
    assert bool((fit_iou > rest_iou).all()), (fit_iou, rest_iou)
    # renders as the template does: same keys, value ranges, white background
    assert set(rest) <= set(out) and out["rgb"].shape == (4, 64, 64, 3) and out["embedding"].shape == (4, 64, 64, 3)
    assert float(out["rgb"][:, 0, 0].min()) == 1.0 and 0 <= float(out["mask"].min()) <= float(out["mask"].max()) <= 1
    assert out["mesh"]["vertices"].shape == (method.full.body.num_vertices, 3)
    assert not out["rgb"].requires_grad and not out["mesh"]["vertices"].requires_grad


def test_same_input_same_output_and_no_grad_leak(cheap, scene):
    with torch.no_grad():
        a = cheap.predict(scene["rgb"], scene["mask"], scene["targets"], input_camera=scene["input_camera"])
        assert not torch.is_grad_enabled()  # the fit's enable_grad does not leak out
    b = cheap.predict(scene["rgb"], scene["mask"], scene["targets"], input_camera=scene["input_camera"])
    for k in ("rgb", "mask", "embedding"):
        assert torch.equal(a[k], b[k]), k
    assert float(a["fit_iou"]) == float(b["fit_iou"])
    assert all(not t.requires_grad and t.grad is None for t in (*cheap.full.body.buffers(), *b.values())
               if isinstance(t, torch.Tensor))


def test_input_camera_is_required_with_one_clear_line(cheap, scene):
    with pytest.raises(InputError, match="needs input_camera") as exc:
        cheap.predict(scene["rgb"], scene["mask"], scene["targets"])
    assert "\n" not in str(exc.value)
    with pytest.raises(InputError, match="camera of the preprocessed input"):
        cheap.predict(scene["rgb"], scene["mask"], scene["targets"], input_camera=scene["input_camera"].resized(32, 32))


def test_empty_mask_gives_an_empty_render(cheap, scene):
    out = cheap.predict(scene["rgb"], torch.zeros_like(scene["mask"]), scene["targets"],
                        input_camera=scene["input_camera"])
    assert float(out["mask"].abs().max()) == 0.0 and torch.equal(out["rgb"], torch.ones(4, 64, 64, 3))
    assert torch.equal(out["embedding"], out["rgb"]) and out["mesh"]["vertices"].shape == (0, 3)
    assert math.isnan(float(out["fit_iou"])) and cheap.last_fit is None


def test_meets_the_method_contract(cheap):
    from moremouse.baselines.contract_check import check_method

    report = check_method(cheap)
    assert report.notes["input_camera=None"].startswith("raises InputError"), report.notes


def test_builds_by_registry_key_with_the_scene_context():
    from moremouse.baselines import build_methods, scene_context

    ctx = scene_context({"name": "procedural"}, {"name": "synthetic"}, {"source": SCENE["source"],
                                                                         "renderer": SCENE["renderer"]})
    methods = build_methods({"fit": {"name": "silhouette_fit", **CHEAP}}, ctx)
    assert methods["fit"].label == "template fitted to silhouette" and methods["fit"].uses_image
    with pytest.raises(ConfigError, match="joint group"):
        build_methods({"fit": {"name": "silhouette_fit", "joints": ["wings"]}}, ctx)
    with pytest.raises(ConfigError, match="one non-negative step count per resolution"):
        build_methods({"fit": {"name": "silhouette_fit", "steps": [3], "resolutions": [32, 64]}}, ctx)


def test_joint_angles_follow_the_pose_prior_convention(method):
    """θ from group angles equals the synthetic pose prior's conversion of the same canonical deltas."""
    from moremouse.body.pose_prior import SyntheticPosePrior

    body = method.full.body
    ja = JointAngles(body, ["spine", "neck", "tail"], ["pitch", "roll", "yaw"])
    assert torch.equal(ja.theta(torch.zeros(1, *ja.shape)), body.rest_theta[None])
    u = torch.linspace(-0.5, 0.5, 9).reshape(1, 3, 3)
    want = SyntheticPosePrior(body).deltas_to_theta(ja.deltas(u).double().numpy())
    assert torch.allclose(ja.theta(u), torch.as_tensor(want, dtype=torch.float32), atol=1e-5)
    a = ja.angles(torch.full((1, 3, 3), 100.0))  # saturated: each joint at its pose-prior limit
    assert bool((a <= ja.hi + 1e-6).all()) and bool((a > 0).all())


def test_centring_matches_the_scene_source(method):
    """A coarse fitting proxy is centred on the full mesh's posed vertex mean (as mesh_body centres the
    full mesh), not on its own."""
    theta = method.angles.theta(torch.tensor([[[0.3, -0.2], [0.1, 0.4], [0.2, 0.8]]]))
    full_body, proxy_body = method.full.body, method.posed.body
    with torch.no_grad():
        full = PosedTemplate(full_body, full_body, "centroid", 1.0).vertices(theta)
        raw_full = PosedTemplate(full_body, full_body, "origin", 1.0).vertices(theta)
        raw_proxy = PosedTemplate(proxy_body, full_body, "origin", 1.0).vertices(theta)
        proxy = PosedTemplate(proxy_body, full_body, "centroid", 1.0).vertices(theta)
    assert proxy_body.num_vertices < full_body.num_vertices
    assert float(full.mean(1).abs().max()) < 1e-3  # mm
    assert torch.allclose(proxy, raw_proxy - raw_full.mean(1, keepdim=True), atol=1e-3)
