import numpy as np
import pytest
import torch

from moremouse.body import time_split
from moremouse.body.pose_behaviours import BEHAVIOURS
from moremouse.registry import build

T = 400  # 4 s at 100 fps


@pytest.fixture(scope="module")
def procedural():
    return build("body", "procedural")


def _check_sequence(body, seed=0):
    prior = build("pose_prior", "synthetic", body=body, seed=seed, fps=100)
    p = prior.sample_sequence(T)
    assert p.theta.shape == (T, body.num_joints, 3) and p.translation.shape == (T, 3)
    # smooth: bounded change per frame in θ and in posed joints (mm)
    assert (p.theta[1:] - p.theta[:-1]).abs().max() < 0.3
    G = body.world_transforms(p)
    from moremouse.body import apply_global

    J = apply_global(G[..., :3, 3], p)
    assert (J[1:] - J[:-1]).norm(dim=-1).max() < 10.0  # < 1 m/s for any joint (tail tip whips fastest)
    # on the floor, inside the 40 cm arena
    assert J[..., 2].min() > -1.0 and (J[..., 2].min(1).values < 5.0).all()
    body_j = [i for i in range(body.num_joints) if i not in prior.groups["tail"]]
    assert J[:, body_j, :2].abs().max() < 200  # the body (not the tail tip) stays inside the arena
    assert p.translation[:, :2].abs().max() < 200
    # anatomical limits hold on the canonical deltas
    c = prior.sample_controls(T)
    lim = prior.limits
    assert (c["deltas"] >= lim[None, ..., 0] - 1e-9).all() and (c["deltas"] <= lim[None, ..., 1] + 1e-9).all()
    return prior, p


def test_procedural_deterministic_smooth_limited(procedural):
    prior, p = _check_sequence(procedural)
    again = build("pose_prior", "synthetic", body=procedural, seed=0).sample_sequence(T)
    assert torch.equal(p.theta, again.theta) and torch.equal(p.translation, again.translation)
    other = build("pose_prior", "synthetic", body=procedural, seed=1).sample_sequence(T)
    assert not torch.allclose(p.theta, other.theta)
    # it moves: the mouse travels and the legs swing
    assert (p.translation[-1, :2] - p.translation[0, :2]).norm() > 10 or p.rotation[:, 2].std() > 0.1
    legs = prior.groups["leg_fl"]
    assert p.theta[:, legs].std(0).max() > 0.05


def test_behaviours_all_occur_over_a_long_sequence(procedural):
    prior = build("pose_prior", "synthetic", body=procedural, seed=3)
    W = prior.sample_controls(6000)["weights"]
    assert np.allclose(W.sum(1), 1.0)
    assert (W.max(0) > 0.99).all(), dict(zip(BEHAVIOURS, W.max(0)))


@pytest.mark.slow
@pytest.mark.assets("mammal_mouse", "other/google_mouse_pose_analysis")
def test_other_models():
    for name, kw in (("mammal", {"drop_mouth_interior": True}), ("google", {})):
        body = build("body", name, **kw)
        prior, p = _check_sequence(body, seed=2)
        if name == "mammal":  # θ stays near the rest θ spelling (no 2π jumps)
            assert (p.theta - body.rest_theta).norm(dim=-1).max() < 3.0


def test_time_split_thirds():
    tr, va, te = (time_split(18000, s) for s in ("train", "val", "test"))
    assert (tr.start, tr.stop, va.start, va.stop, te.start, te.stop) == (0, 6000, 6000, 12000, 12000, 18000)
    parts = [list(time_split(10, s)) for s in ("train", "val", "test")]
    assert sum(parts, []) == list(range(10)) and len(parts[0]) == len(parts[2]) == 3
    with pytest.raises(ValueError, match="split"):
        time_split(10, "dev")
