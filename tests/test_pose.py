"""The pose estimator stage (moremouse.pose): viewpoint parametrisation, banks, network, training,
checkpoints, retrieval, keypoint metrics."""

import math

import numpy as np
import pytest
import torch
from omegaconf import OmegaConf

from moremouse.errors import InputError
from moremouse.metrics.keypoints import group_means, joint_errors, procrustes_align
from moremouse.pose.viewpoint import (angle_between, decode_direction, direction_bins, roll_matrix, soft_labels,
                                      split_viewpoint, viewpoint_rotation)

pytestmark = pytest.mark.usefixtures("one_thread")


@pytest.fixture(scope="module")
def scene():
    """(generation, body cfg, prior cfg, source) of the embedded default's dense-view data."""
    from moremouse.data.generate import build_source

    gen = OmegaConf.to_container(OmegaConf.load("configs/data/tiny.yaml").generation, resolve=True)
    body = OmegaConf.to_container(OmegaConf.load("configs/body/procedural.yaml"), resolve=True)
    prior = OmegaConf.to_container(OmegaConf.load("configs/pose_prior/default.yaml"), resolve=True)
    return gen, body, prior, build_source(gen, body, prior, "cpu")


def random_rotations(n, seed=0):
    g = torch.Generator().manual_seed(seed)
    d = torch.nn.functional.normalize(torch.randn(n, 3, generator=g), dim=-1)
    return viewpoint_rotation(d, (torch.rand(n, generator=g) * 2 - 1) * math.pi)


def test_viewpoint_round_trip_and_angles():
    R = random_rotations(16)
    assert torch.allclose(R @ R.transpose(1, 2), torch.eye(3).expand(16, 3, 3), atol=1e-5)
    d, roll = split_viewpoint(R)
    assert torch.allclose(viewpoint_rotation(d, roll), R, atol=1e-5)
    assert angle_between(R, R).max() < 0.1
    # a pure roll of 30 degrees is a 30-degree rotation
    assert torch.allclose(angle_between(roll_matrix(torch.full((16,), math.radians(30))) @ R, R),
                          torch.full((16,), 30.0), atol=0.05)
    # the camera looks at the origin: its centre -R^T t lies along the direction
    assert torch.allclose(d, -R[:, 2], atol=1e-6)


def test_soft_labels_decode_one_mode_not_the_mean():
    bins = direction_bins(256)
    d = torch.nn.functional.normalize(torch.tensor([[0.3, -0.9, 0.2], [1.0, 0.0, 0.0]]), dim=-1)
    lab = soft_labels(d, bins, 8.0)
    assert torch.allclose(lab.sum(-1), torch.ones(2))
    back = decode_direction(lab.log(), bins)
    assert torch.rad2deg(torch.acos((back * d).sum(-1).clamp(-1, 1))).max() < 3.0
    # two opposite modes: the decoded direction is (near) one of them, never their mean (the zero vector)
    two = 0.5 * soft_labels(d[1:], bins, 8.0) + 0.5 * soft_labels(-d[1:], bins, 8.0)
    out = decode_direction(two.log(), bins)[0]
    assert min(float((out - d[1]).norm()), float((out + d[1]).norm())) < 0.1


def test_procrustes_and_mpjpe():
    g = np.random.default_rng(0)
    gt = g.normal(size=(22, 3)) * 20
    q, _ = np.linalg.qr(g.normal(size=(3, 3)))
    q *= np.sign(np.linalg.det(q))
    pred = 1.3 * gt @ q.T + np.array([5.0, -2.0, 1.0])
    assert np.abs(procrustes_align(pred, gt) - gt).max() < 1e-6
    gt_nan = gt.copy()
    gt_nan[3] = np.nan
    e = joint_errors(pred[None], gt_nan[None], aligned=True)
    assert np.isnan(e[0, 3]) and np.nanmax(e) < 1e-6
    raw = joint_errors(pred[None], gt[None])
    assert raw.min() > 0
    gm = group_means(raw)
    assert set(gm) == {"all", "head", "spine", "tail", "limbs"} and gm["all"].shape == (1,)
    with pytest.raises(ValueError):
        joint_errors(pred[None, :5], gt[None])


def test_roll_augmentation_matches_a_rolled_camera(scene):
    """The image-space roll of the training augmentation equals rendering with the rolled camera."""
    from moremouse.cameras import Cameras
    from moremouse.cameras.rigs import intrinsics_from_fov, look_at
    from moremouse.pose.train import PoseTrainConfig, augment

    gen, _, _, src = scene
    d = torch.nn.functional.normalize(torch.tensor([[0.6, -0.7, 0.4]]), dim=-1)
    R0, t0 = look_at(2.22 * d)
    K = intrinsics_from_fov(29.86, 192, 192, 1)
    base = src.render_scene(3, Cameras(K, R0, t0, 192, 192, None, ["a"]))
    cfg = PoseTrainConfig(roll_deg=40.0, color_gain=0.0, gamma=0.0)
    _, m_aug, R_aug = augment(base["rgb"], base["mask"], R0, cfg, torch.Generator().manual_seed(3))
    rolled = src.render_scene(3, Cameras(K, R_aug, torch.einsum("nij,nj->ni", R_aug, -(2.22 * d)), 192, 192, None, ["b"]))
    a, b = m_aug[0, ..., 0] > 0.5, rolled["mask"][0, ..., 0] > 0.5
    iou = float((a & b).sum()) / float((a | b).sum())
    assert angle_between(R_aug, R0)[0] > 1.0
    assert iou > 0.95, iou
    unrolled = base["mask"][0, ..., 0] > 0.5
    assert float((unrolled & b).sum()) / float((unrolled | b).sum()) < iou


def test_bank_estimator_training_checkpoint_and_retrieval(scene, tmp_path):
    from moremouse.pose.bank import BankSpec, build_bank, scene_keypoints
    from moremouse.pose.checkpoint import load_pose_estimator, save_pose_checkpoint
    from moremouse.pose.estimator import posed_body
    from moremouse.pose.references import BankRetrieval
    from moremouse.pose.train import PoseTrainConfig, bank_tensors, train_estimator
    from moremouse.registry import build
    from moremouse.utils.checkpoint import CheckpointError

    gen, body_cfg, _, src = scene
    spec = BankSpec(max_frames=2, views_per_frame=4, render_size=64, input_size=32)
    bank = build_bank(src, gen, spec, progress=False)
    assert bank["rgb"].shape == (8, 32, 32, 3) and bank["mask"].shape == (8, 32, 32)
    assert bank["keypoints"].shape == (2, 22, 3) and bank["K_pre"].shape == (8, 3, 3)
    # keypoints are in the canonical scene frame of the renders: they project inside the mask
    t = bank_tensors(bank)
    kp = t["keypoints"][0]
    assert torch.allclose(kp, scene_keypoints(src, int(bank["frames"][0])))
    # the posed body of the true θ reproduces the bank's keypoints
    pb = posed_body(src.body, t["theta"][:1], t["bone_lengths"][:1], "centroid", src.mm_to_unit)
    assert (pb["keypoints"][0] - kp).abs().max() < 1e-4
    net = build("pose_estimator", "cnn", num_joints=src.body.num_joints, num_bone_params=src.body.num_bone_params,
                input_size=32, width=8, hidden=32, num_bins=64)
    hist = train_estimator(net, src.body, bank, PoseTrainConfig(steps=40, batch_size=8, log_every=20, roll_deg=0.0,
                                                                color_gain=0.0, gamma=0.0), progress=False)
    assert hist[-1]["direction"] < hist[0]["direction"]
    # the θ basis spans the training poses
    c = net.theta_coefficients(t["theta"])
    assert (net.theta_from_coeffs(c) - t["theta"]).abs().max() < 1e-3
    path = save_pose_checkpoint(tmp_path / "pose.pt", net, {"estimator": {"name": "cnn", "num_joints": src.body.num_joints,
                                "num_bone_params": src.body.num_bone_params, "input_size": 32, "width": 8,
                                "hidden": 32, "num_bins": 64}, "body": body_cfg, "center": "centroid",
                                "mm_to_unit": src.mm_to_unit, "input_size": 32, "input_fraction": 0.75})
    loaded = load_pose_estimator(path)
    rgb, mask = t["rgb"][:3].float() / 255, t["mask"][:3].float()[..., None] / 255
    a, b = net.estimate(rgb, mask), loaded.net.estimate(rgb, mask)
    assert torch.allclose(a.R, b.R) and torch.allclose(a.theta, b.theta)
    bad = tmp_path / "bad.pt"
    bad.write_bytes(path.read_bytes()[:1000])
    with pytest.raises(CheckpointError):
        load_pose_estimator(bad)
    torch.save({"format": "something-else"}, tmp_path / "other.pt")
    with pytest.raises(CheckpointError, match="not a moremouse pose-estimator"):
        load_pose_estimator(tmp_path / "other.pt")
    # retrieval finds a bank input itself
    ret = BankRetrieval(bank, size=32)
    assert ret.match(mask).tolist() == [0, 1, 2]
    with pytest.raises(InputError):
        net.estimate(torch.zeros(1, 16, 16, 3), torch.zeros(1, 16, 16, 1))


def test_calibrated_floor_placement_uses_the_estimated_viewpoint():
    """The animal is turned so that the rig camera sees it from the estimated direction, and its
    lowest posed-body point touches the floor z = 0, its centre on the mask-centroid ray."""
    from moremouse.cameras import PAPER_MM_TO_UNIT
    from moremouse.cameras.rigs import dannce_like_rig
    from moremouse.evaluation.real_scene import scene_cameras
    from moremouse.pose.infer import FramePose
    from moremouse.reconstruct.camera import calibrated_placement

    rig = dannce_like_rig()
    cam = rig[[2]].to(dtype=torch.float32)
    R_est = random_rotations(1, seed=4)[0]
    g = torch.Generator().manual_seed(0)
    verts = (torch.rand(500, 3, generator=g) - 0.5) * torch.tensor([0.5, 0.2, 0.15])   # scene units
    pose = FramePose(R=R_est, theta=torch.zeros(1, 3), bone_lengths=torch.zeros(0), keypoints=verts[:22],
                     vertices=verts, faces=torch.zeros(0, 3, dtype=torch.long), direction_confidence=1.0)
    centroid = torch.tensor([cam.width / 2 + 40.0, cam.height / 2 - 25.0])
    subject, M, info = calibrated_placement(cam, centroid, pose, "floor")
    world = (verts.double() / PAPER_MM_TO_UNIT) @ M.double() + subject.double()
    assert abs(float(world[:, 2].min())) < 1e-3 and info["placement"] == "floor"
    scene = scene_cameras(cam, subject, M, PAPER_MM_TO_UNIT)
    assert angle_between(scene.R.double(), R_est[None].double())[0] < 0.05      # camera orientation = estimate
    uv = cam.K[0].double() @ (cam.R[0].double() @ subject.double() + cam.t[0].double())
    assert torch.allclose(uv[:2] / uv[2], centroid.double(), atol=1e-3)           # centre on the centroid ray
    # placement "height" keeps the configured height; no pose keeps the rig's axes
    s2, _, i2 = calibrated_placement(cam, centroid, pose, "height", 30.0)
    assert abs(float(s2[2]) - 30.0) < 1e-3 and i2["placement"] == "height"
    s3, M3, _ = calibrated_placement(cam, centroid, None)
    assert M3 is None and abs(float(s3[2]) - 30.0) < 1e-3
    # a posture whose centre would sit above where the (downward) ray starts: fall back to the height
    tall = FramePose(R=R_est, theta=torch.zeros(1, 3), bone_lengths=torch.zeros(0), keypoints=verts[:22],
                     vertices=verts * 8.0, faces=torch.zeros(0, 3, dtype=torch.long), direction_confidence=1.0)
    s4, _, i4 = calibrated_placement(cam, centroid, tall, "floor", 30.0)
    assert i4["placement"].startswith("height (floor height unreachable)") and abs(float(s4[2]) - 30.0) < 1e-3


def test_pose_scores_are_zero_for_the_truth_and_grow_with_errors():
    from moremouse.evaluation.pose_eval import compare, method_scores, summarise
    from moremouse.pose.viewpoint import roll_matrix

    R = random_rotations(8, seed=2)
    kp = torch.randn(8, 22, 3, generator=torch.Generator().manual_seed(1)) * 0.1
    s = summarise(method_scores(R, kp, R, kp, 180.0))
    assert s["median_angle_deg"] < 0.1 and s["within_15"] == 1.0 and s["mpjpe_raw_mm"]["all"] < 1e-6
    R_bad = roll_matrix(torch.full((8,), math.radians(40))) @ R
    bad = method_scores(R_bad, kp, R, kp, 180.0)
    sb = summarise(bad)
    assert abs(sb["median_angle_deg"] - 40) < 0.1 and sb["within_30"] == 0.0
    assert sb["mpjpe_raw_mm"]["all"] > 1 and sb["mpjpe_pa_mm"]["all"] < 1e-6   # Procrustes removes the rotation
    c = compare(method_scores(R, kp, R, kp, 180.0), bad, np.repeat(np.arange(4), 2))
    assert c["angle"]["mean_diff"] < -39 and c["angle"]["ci95"][1] < 0


def test_sphere_input_camera_takes_the_estimated_viewpoint():
    from moremouse.errors import ConfigError
    from moremouse.pose.infer import FramePose
    from moremouse.reconstruct.camera import CameraConfig, input_camera

    R_est = random_rotations(1, seed=7)[0]
    pose = FramePose(R=R_est, theta=torch.zeros(1, 3), bone_lengths=torch.zeros(0), keypoints=torch.zeros(22, 3),
                     vertices=torch.zeros(4, 3), faces=torch.zeros(0, 3, dtype=torch.long), direction_confidence=1.0)
    cam, info = input_camera(CameraConfig(), (100, 120), torch.tensor([60.0, 50.0]), 40.0, torch.eye(3), (100, 120), pose)
    assert torch.allclose(cam.R[0], R_est, atol=1e-6) and float(cam.centers[0].norm()) == pytest.approx(2.22, rel=1e-5)
    assert info["viewpoint"] == "estimate"
    d = -R_est[2]
    assert info["azimuth_deg"] == pytest.approx(math.degrees(math.atan2(float(d[1]), float(d[0]))), abs=1e-4)
    with pytest.raises(ConfigError, match="viewpoint=estimate needs"):
        input_camera(CameraConfig(), (100, 120), torch.tensor([60.0, 50.0]), 40.0, torch.eye(3), (100, 120))
    with pytest.raises(ConfigError, match="camera.viewpoint"):
        CameraConfig(viewpoint="guess")


def test_concat_banks_offsets_frames_and_refuses_bad_extra_sources():
    from moremouse.errors import ConfigError
    from moremouse.pose.bank import BankSpec
    from moremouse.pose.run import concat_banks, extra_banks

    def bank(nf, v, with_k=True):
        b = {"rgb": np.zeros((nf * v, 4, 4, 3), np.uint8), "mask": np.zeros((nf * v, 4, 4), np.uint8),
             "direction": np.zeros((nf * v, 3), np.float32), "view_frame": np.repeat(np.arange(nf), v),
             "frames": np.arange(nf), "keypoints": np.random.rand(nf, 22, 3).astype(np.float32),
             "theta": np.zeros((nf, 2, 3), np.float32), "bone_lengths": np.zeros((nf, 0), np.float32)}
        if with_k:
            b["K_pre"] = np.zeros((nf * v, 3, 3), np.float32)
        return b

    a, b = bank(3, 2, with_k=False), bank(2, 4)
    c = concat_banks([a, b])
    assert len(c["rgb"]) == 14 and len(c["frames"]) == 5 and "K_pre" not in c
    # every view still points at its own frame's keypoints
    assert np.array_equal(c["keypoints"][c["view_frame"][6:]], b["keypoints"][b["view_frame"]])
    with pytest.raises(ConfigError, match="pose_prior"):
        extra_banks([{"max_frames": 3}], {}, {}, BankSpec(), False)
    with pytest.raises(ConfigError, match="unknown keys"):
        extra_banks([{"pose_prior": {"name": "synthetic"}, "views": 3}], {}, {}, BankSpec(), False)
