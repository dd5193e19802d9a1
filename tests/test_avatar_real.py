"""Issue #13 §3, the avatar on the real frame 0: the capture with the fitted Ψ, the avatar's colours
initialised from the real UV texture, the held-out camera kept out of training, the textured-mesh
reference. Needs the shared real assets (skipped without them); tiny sizes, a few fit iterations."""

import json

import numpy as np
import pytest
import torch

FRAME0 = "real/markerless_mouse_1/frame0_mammal"
# slow: the module's capture import and avatar fits take ~15 s on 2 cores
pytestmark = [pytest.mark.assets(f"{FRAME0}/mammal_fits_world_mm/mouse_frame0.obj"), pytest.mark.slow]
SIZE = (64, 57)  # 1/10 of the 640x569 tiles
QUICK_FIT = {"iterations": [0, 1, 1]}  # a rough fit: enough to test the plumbing, not the residual


@pytest.fixture(scope="module")
def real_pose_capture(tmp_path_factory):
    from moremouse.capture.real_pose import import_frame0_with_pose

    tmp = tmp_path_factory.mktemp("real_pose")
    out, report = import_frame0_with_pose(tmp / "capture", size=SIZE, options=QUICK_FIT, cache=tmp / "fits")
    return out, report, tmp


def test_capture_carries_the_fitted_pose(real_pose_capture):
    from moremouse.body.base import PoseParams
    from moremouse.body.fit_mesh import target_for_body
    from moremouse.capture import CaptureSequence
    from moremouse.capture.real_pose import frame0_pose
    from moremouse.registry import build

    root, report, tmp = real_pose_capture
    seq = CaptureSequence(root)
    assert (seq.cameras.width, seq.cameras.height) == SIZE
    fr = seq.frame(0)
    assert fr["images"].shape == (6, SIZE[1], SIZE[0], 3) and fr["masks"].shape == (6, SIZE[1], SIZE[0], 1)
    params = fr["params"]
    assert isinstance(params, PoseParams) and params.batch_size == 1
    # the stored Ψ drives the MAMMAL body onto the fit mesh (the vertices beside it), up to this rough fit
    body = build("body", "mammal", drop_mouth_interior=True)
    v = body(params).vertices[0]
    target = torch.as_tensor(target_for_body(body, np.asarray(fr["vertices"], np.float64)), dtype=v.dtype)
    err = (v - target).norm(dim=-1).mean()
    assert abs(float(err) - report["residual_mm"]["mean"]) < 1e-2 and float(err) < 30.0
    # the fit is cached beside nothing but the given cache folder, and a second call reads it back
    cached = list((tmp / "fits").glob("frame0_mammal-*.npz"))
    assert len(cached) == 1 and json.loads(cached[0].with_suffix(".json").read_text())["residual_mm"]
    again, _ = frame0_pose(options=QUICK_FIT, cache=tmp / "fits")
    assert torch.equal(again.theta, params.theta)


def _avatar(init_texture, **kw):
    from moremouse.avatar.model import AGAMAvatar

    return AGAMAvatar(body={"name": "mammal", "drop_mouth_interior": True}, uv_resolution=32, base_channels=4,
                      depth=2, style_dim=8, max_channels=8, embedding=False, texel_bias=True, init_texture=init_texture,
                      background=[0.0, 0.0, 0.0], **kw)


def test_texture_init_puts_the_real_texture_on_the_gaussians(real_pose_capture):
    from moremouse.body.texture import load_uv_texture
    from moremouse.render.mesh.interp import sample_texture

    root, _, _ = real_pose_capture
    from moremouse.capture import CaptureSequence

    pose = CaptureSequence(root).frame(0)["params"]
    av = _avatar("real")
    lay, body = av.layout, av.body
    uv = (lay.bary[..., None] * body.uvs[body.uv_faces[lay.face_id]]).sum(1)  # each Gaussian's UV
    expected = sample_texture(torch.from_numpy(load_uv_texture("real")).float(), uv).clamp(1e-3, 1 - 1e-3)
    with torch.no_grad():
        colors = av(pose)["colors"][0]
    # the StyleUNet outputs start near zero: the Gaussians start with the texture's colours
    assert (colors - expected).abs().max() < 0.02
    assert expected.std(0).min() > 0.02  # a real texture, not a constant
    grey = _avatar(None)
    with torch.no_grad():
        assert (grey(pose)["colors"][0] - 0.5).abs().max() < 0.02
    assert (colors - 0.5).abs().mean() > 0.1


def test_holdout_camera_is_never_trained_on(real_pose_capture):
    from hydra import compose, initialize_config_module

    from moremouse.avatar.data import AvatarDataModule
    from moremouse.avatar.system import AGAMSystem

    root, _, _ = real_pose_capture
    with initialize_config_module(config_module="moremouse.configs", version_base="1.3"):
        cfg = compose(config_name="train", overrides=["experiment=agam_real_frame0", "holdout_camera=3",
                                                      f"avatar_data.root={root}"])
    assert list(cfg.avatar_data.holdout_cameras) == [3] and cfg.body.name == "mammal"
    assert cfg.avatar.init_texture == "real" and cfg.body.texture_path == "real"
    dm = AvatarDataModule(cfg.avatar_data, cfg.body, cfg.pose_prior, str(root.parent), background=[0.0, 0.0, 0.0])
    dm.setup("fit")
    assert dm.split.holdout_cameras == [3] and dm.split.train_cameras == [0, 1, 2, 4, 5]
    avatar_cfg = {**{k: v for k, v in dict(cfg.avatar).items()}, "uv_resolution": 32, "base_channels": 4, "depth": 2,
                  "style_dim": 8, "max_channels": 8, "embedding": False}
    system = AGAMSystem(avatar_cfg, cfg.body, cfg.optim, views_per_step=6)  # asks for more than the 5 left
    system.cameras, system.split = dm.cameras, dm.split
    batch = next(iter(dm.train_dataloader()))
    seen = []

    def recording_splat(gauss, index, cams):  # records the cameras; a cheap stand-in image for the loss
        seen.extend(cams.names)
        v, h, w = len(cams), cams.height, cams.width
        rgb = gauss["colors"][index].mean(0).expand(v, h, w, 3)
        return {"rgb": rgb, "mask": rgb[..., :1], "depth": rgb[..., :1]}

    system.avatar.splat = recording_splat  # (the real splat of ~26k Gaussians is what the driver runs)
    torch.manual_seed(0)
    for step in range(2):
        loss = system.training_step(batch, step)
        assert torch.isfinite(loss)
    loss.backward()
    assert system.avatar.bias.grad.abs().sum() > 0
    assert len(seen) == 10
    # Camera4 never drawn, the other four every step
    assert sorted(set(seen)) == sorted(dm.cameras.names[i] for i in (0, 1, 2, 4, 5))


def test_textured_mesh_reference_renders(real_pose_capture):
    from moremouse.avatar.real_frame import masked_ground_truth, render_textured_mesh, score_holdout
    from moremouse.capture import CaptureSequence

    seq = CaptureSequence(real_pose_capture[0])
    ref = render_textured_mesh(seq.cameras[[0, 4]])
    gt, mask = masked_ground_truth(seq, [0, 4])
    assert ref["rgb"].shape == gt.shape and ref["mask"].shape == mask.shape
    inside = ref["rgb"][mask[..., 0] > 0.5]
    assert inside.std(0).min() > 0.01 and (ref["rgb"][mask[..., 0] < 0.5] < 0.5).float().mean() > 0.95
    for s in score_holdout(ref, gt, mask):
        assert s["iou"] > 0.8 and 10.0 < s["psnr"] < 60.0 and 0.0 < s["ssim"] <= 1.0  # masks are this mesh's
