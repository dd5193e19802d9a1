"""Real poses (issue #20 §3): the batched keypoint fit, the ``dannce`` pose source, the real labels."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from moremouse.body import time_split
from moremouse.body.dannce_poses import DANNCE22_NAMES, LABELS, SPLIT_FRAMES, format_report, rearing
from moremouse.body.fit_keypoints import KeypointFitOptions, fit_body_to_keypoints, keypoint_joints
from moremouse.body.pose_prior import spread_index
from moremouse.errors import ConfigError, InputNotFoundError
from moremouse.registry import build

pytestmark = pytest.mark.usefixtures("one_thread")

#: video frames of the fake label set: 5 in train (0-5999), 4 in val, 3 in test (12000-17999)
FAKE_FRAMES = np.array([10, 900, 2500, 4000, 5999, 6000, 7000, 9000, 11999, 12000, 15000, 17999])
#: keypoints set to NaN in the fake labels (frame, keypoint): limbs, as in the real labels
FAKE_MISSING = [(0, 17), (1, 13), (2, 14), (3, 20), (4, 12), (5, 9), (6, 10), (7, 15), (8, 17), (9, 20),
                (10, 14), (11, 19), (3, 17), (6, 21)]


@pytest.fixture(scope="module")
def procedural():
    return build("body", "procedural")


@pytest.fixture(scope="module")
def truth(procedural):
    """Known Ψ (synthetic behaviour poses, one shared non-zero shape) and its keypoints, some NaN."""
    p = build("pose_prior", "synthetic", body=procedural, seed=2).sample_sequence(1200)[::100]
    g = torch.Generator().manual_seed(0)
    p.bone_lengths[:] = 0.3 * torch.randn(1, procedural.num_bone_params, generator=g)
    p.scale[:] = 1.1
    with torch.no_grad():
        kp = procedural(p).keypoints.double().numpy()
    labels = kp.copy()
    for f, k in FAKE_MISSING:
        labels[f, k] = np.nan
    return p, kp, labels


@pytest.fixture(scope="module")
def fake_assets(tmp_path_factory, truth):
    """A real-assets folder holding only a DANNCE-format labels.npz made from the known Ψ, in shuffled order."""
    root = tmp_path_factory.mktemp("assets")
    d = root / "real" / "markerless_mouse_1"
    d.mkdir(parents=True)
    order = np.random.default_rng(1).permutation(len(FAKE_FRAMES))
    np.savez(d / "labels.npz", keypoints3d_mm=truth[2][order], frame_index=FAKE_FRAMES[order],
             keypoint_names=np.array(DANNCE22_NAMES))
    return root


#: a short fit for the pose-source tests (~1 s instead of ~6 s on 2 loaded cores; keypoints within 2.7 mm of
#: the known Ψ, measured): the default fit's accuracy is test_fit_recovers_known_poses_with_missing_keypoints'
QUICK_FIT = {"iterations": [30, 60, 200], "data_prior_iterations": 100}


@pytest.fixture(scope="module")
def fake_prior(fake_assets, procedural, tmp_path_factory):
    cache = tmp_path_factory.mktemp("cache")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("MOREMOUSE_CACHE", str(cache))
        prior = build("pose_prior", "dannce", body=procedural, fit=QUICK_FIT, assets=str(fake_assets))
    return prior, cache


@pytest.mark.slow  # the default fit, ~6.6 s on 2 loaded cores
def test_fit_recovers_known_poses_with_missing_keypoints(procedural, truth):
    p_true, kp_true, labels = truth
    params, rep = fit_body_to_keypoints(procedural, labels)
    with torch.no_grad():
        kp = procedural(params).keypoints.double().numpy()
    d = np.linalg.norm(kp - kp_true, axis=-1)
    miss = np.isnan(labels[..., 0])
    assert miss.sum() == len(FAKE_MISSING)
    # visible keypoints: sub-mm median; the worst (a bent tail's middle) is pulled by the pose prior (2.4 mm)
    assert np.median(d[~miss]) < 0.5 and d[~miss].max() < 3.0, d[~miss].max()
    assert d[miss].max() < 5.0, d[miss]                    # the missing ones follow from the pose prior
    assert rep["residual_mm"]["overall"]["n"] == (~miss).sum()
    assert abs(rep["residual_mm"]["overall"]["median"] - np.median(d[~miss])) < 1e-3
    # Ψ_g: heading only (a rotation about world z); the shape is shared by all frames
    assert params.rotation[:, :2].abs().max() < 1e-6
    assert torch.equal(params.scale, params.scale[:1].expand_as(params.scale))
    assert abs(float(params.scale[0]) - 1.1) < 0.05
    assert params.theta.dtype == torch.float32 and params.theta.shape == p_true.theta.shape


def test_fit_fails_on_wrong_input(procedural):
    with pytest.raises(ValueError, match=r"\(B,22,3\)"):
        fit_body_to_keypoints(procedural, np.zeros((2, 21, 3)))
    y = np.zeros((2, 22, 3))
    y[1, 3:] = np.nan
    with pytest.raises(ValueError, match="fewer than 4"):
        fit_body_to_keypoints(procedural, y)
    with pytest.raises(ConfigError, match="unknown option"):
        KeypointFitOptions.from_dict({"pose_wieght": 1.0})
    with pytest.raises(ConfigError, match="pose_prior.version=1"):  # refused before any asset is read
        build("pose_prior", "dannce", body=procedural, version=1)


def test_keypoint_joints_frees_only_joints_that_move_keypoints(procedural):
    moves = keypoint_joints(procedural)
    names = procedural.joint_names
    assert moves[names.index("root")] and moves[names.index("knee_l")] and moves[names.index("tail_10")]
    # a keypoint joint's own rotation moves nothing of the regressor: tail tip, paws, ear tips, snout end
    for n in ("tail_11", "fore_paw_l", "hind_paw_r", "ear_tip_l", "snout_end"):
        assert not moves[names.index(n)], n


def _check_keypoint_model(body, all_joints):
    from moremouse.body.base import PoseParams
    from moremouse.body.fit_keypoints import KeypointModel, _theta_from_delta

    m = KeypointModel(body, all_joints=all_joints)
    B, J = 3, body.num_joints
    g = torch.Generator().manual_seed(1)
    delta = 0.3 * torch.randn(B, J, 3, generator=g, dtype=torch.float64)
    bones = 0.5 * torch.randn(B, body.num_bone_params, generator=g, dtype=torch.float64)
    t = 10 * torch.randn(B, 3, generator=g, dtype=torch.float64)
    R = torch.eye(3, dtype=torch.float64).expand(B, 3, 3)
    kp, joints = m.forward(delta, bones, R, t, torch.full((B, 1), 0.1, dtype=torch.float64))
    p = PoseParams(theta=torch.as_tensor(_theta_from_delta(m, delta)), bone_lengths=bones,
                   rotation=torch.zeros(B, 3, dtype=torch.float64), translation=t,
                   scale=torch.full((B, 1), float(np.exp(0.1)), dtype=torch.float64)).to(dtype=torch.float32)
    with torch.no_grad():
        out = body(p)
    assert (kp - out.keypoints.double()).abs().max() < 1e-3
    assert (joints - out.joints.double()[:, m.keep]).abs().max() < 1e-3
    return m


def test_keypoint_model_matches_the_body(procedural):
    """The fit's forward pass (keypoint vertices only) gives the body's own keypoints and joints."""
    m = _check_keypoint_model(procedural, all_joints=False)
    assert len(m.keep) == procedural.num_joints  # every procedural joint carries a keypoint or a keypoint's child


@pytest.mark.assets("mammal_mouse")
def test_pruned_mammal_keypoint_model_matches_the_body():
    """MAMMAL: forward kinematics on the 55 joints the keypoints need gives the full model's keypoints."""
    body = build("body", "mammal", drop_mouth_interior=True)
    assert len(_check_keypoint_model(body, all_joints=False).keep) == 55
    assert len(_check_keypoint_model(body, all_joints=True).keep) == 140


def test_spread_index_meets_every_item_once_under_an_even_subset():
    from moremouse.data.plan import even_subset

    for L, n in ((1000, 40), (1000, 15), (41, 40), (40, 40), (7, 3)):
        idx = spread_index(L, n)
        assert len(idx) == L and idx[0] == 0 and idx[-1] == n - 1 and (np.diff(idx) >= 0).all()
        assert sorted(idx[even_subset(range(L), n)].tolist()) == list(range(n))
    assert spread_index(5, 10).tolist() == [0, 2, 4, 7, 9]  # fewer positions than items: an even pick


def test_pose_source_splits_by_video_frame(fake_prior, procedural, truth):
    prior, _ = fake_prior
    assert prior.frame_index.tolist() == FAKE_FRAMES.tolist()  # sorted by frame, whatever the file order
    T = 30
    seq = prior.sample_sequence(T)
    assert seq.theta.shape == (T, procedural.num_joints, 3)
    assert seq.bone_lengths.shape == (T, procedural.num_bone_params)
    assert seq.rotation.shape == (T, 3) and seq.translation.shape == (T, 3) and seq.scale.shape == (T, 1)
    assert all(getattr(seq, f).dtype == torch.float32 for f in ("theta", "bone_lengths", "rotation", "translation",
                                                                   "scale"))
    frames = prior.frame_index[prior.sequence_frames(T)]
    for split, (a, b) in SPLIT_FRAMES.items():
        got = frames[np.asarray(time_split(T, split))]
        assert ((got >= a) & (got < b)).all(), (split, got)
        assert set(got.tolist()) == {f for f in FAKE_FRAMES.tolist() if a <= f < b}  # every labelled frame used
        assert (np.diff(got) >= 0).all()  # in frame order
    train, fi = prior.split("train")
    assert fi.tolist() == [10, 900, 2500, 4000, 5999] and train.batch_size == 5
    # the served Ψ are the fit: same keypoints as the known poses where labelled
    with torch.no_grad():
        kp = procedural(prior.split("test")[0]).keypoints.double().numpy()
    true_test = truth[1][np.isin(FAKE_FRAMES, [12000, 15000, 17999])]
    assert np.linalg.norm(kp - true_test, axis=-1).max() < 5.0


def test_pose_source_reads_its_cache(fake_prior, fake_assets, procedural, capsys):
    prior, cache = fake_prior
    files = sorted(p.name for p in (cache / "fits").iterdir())
    assert len(files) == 2 and files[0].startswith("dannce_ProceduralMouse-") and files[1].endswith(".npz")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("MOREMOUSE_CACHE", str(cache))
        again = build("pose_prior", "dannce", body=procedural, fit=QUICK_FIT, assets=str(fake_assets))
    assert "fitting" not in capsys.readouterr().err
    assert torch.equal(again.params.theta, prior.params.theta)
    assert "| **all** |" in format_report(again.report)


def test_missing_assets_give_one_line_naming_the_labels(procedural, tmp_path, monkeypatch):
    monkeypatch.setenv("MOREMOUSE_ASSETS", str(tmp_path / "nowhere"))
    with pytest.raises(InputNotFoundError) as exc:
        build("pose_prior", "dannce", body=procedural)
    msg = str(exc.value)
    assert "real/markerless_mouse_1/labels.npz" in msg and "\n" not in msg
    with pytest.raises(InputNotFoundError, match="labels.npz, not found under"):
        build("pose_prior", "dannce", body=procedural, assets=str(tmp_path))


def test_config_composes_with_the_tiny_default():
    from pathlib import Path

    from hydra import compose, initialize_config_dir

    configs = Path(__file__).resolve().parents[1] / "src" / "moremouse" / "configs"
    with initialize_config_dir(str(configs), version_base=None):
        cfg = compose("train", overrides=["experiment=full", "pose_prior=dannce"])
    assert cfg.pose_prior.name == "dannce" and cfg.body.name == "procedural"
    from moremouse.body.dannce_poses import FIT_VERSION

    assert cfg.pose_prior.version == FIT_VERSION  # the yaml follows the code's fit version
    from moremouse.registry import unknown_options

    unknown, _ = unknown_options("pose_prior", "dannce", set(cfg.pose_prior) - {"name"})
    assert not unknown


# -- the real labels (../shared/assets) --------------------------------------------------------------

@pytest.fixture(scope="module")
def real_labels(assets_root):
    from moremouse.body.dannce_poses import load_labels

    return load_labels(assets_root)


@pytest.mark.assets(LABELS)
def test_real_labels_floor_rearing_and_splits(real_labels):
    kp, fi = real_labels["keypoints"], real_labels["frame_index"]
    assert kp.shape == (81, 22, 3) and (np.diff(fi) > 0).all()
    # the floor is z = 0: every frame's lowest label sits 0.5-3 mm above it (paw markers)
    low = np.nanmin(kp[..., 2], axis=1)
    assert (low > 0.5).all() and (low < 3.0).all()
    assert int(rearing(kp).sum()) == 23
    counts = {s: int(((fi >= a) & (fi < b)).sum()) for s, (a, b) in SPLIT_FRAMES.items()}
    assert counts == {"train": 40, "val": 26, "test": 15}


@pytest.mark.slow  # a full fit of the 81 real frames: ~14 s (procedural), ~41 s (MAMMAL) on 2 loaded cores
@pytest.mark.assets(LABELS)
@pytest.mark.parametrize("body_cfg, median_mm, p90_mm", [
    pytest.param({"name": "procedural"}, 3.0, 7.0, id="procedural"),  # measured 2.27 / 5.00 (docs/real_poses.md)
    pytest.param({"name": "mammal", "drop_mouth_interior": True}, 2.0, 4.0, id="mammal",  # measured 1.34 / 3.17
                 marks=pytest.mark.assets("mammal_mouse")),
])
def test_real_fit_residual_bound(real_labels, assets_root, body_cfg, median_mm, p90_mm, tmp_path):
    from moremouse.body.dannce_poses import dannce_poses
    from moremouse.registry import build_from_cfg

    body = build_from_cfg("body", body_cfg)
    params, fi, rep = dannce_poses(body, assets_root=assets_root, cache=tmp_path)
    o = rep["residual_mm"]["overall"]
    assert o["n"] == int(np.isfinite(real_labels["keypoints"][..., 0]).sum()) == 1715
    assert o["median"] < median_mm and o["p90"] < p90_mm, o
    assert max(r["median"] for r in rep["residual_mm"]["per_keypoint"].values()) < 15.0
    assert rep["rearing_frames"] == {"labels": 23, "fit": 23}
    assert rep["lowest_joint_mm"] > -5.0  # nothing sinks into the floor
    assert params.batch_size == 81 and fi.tolist() == real_labels["frame_index"].tolist()
