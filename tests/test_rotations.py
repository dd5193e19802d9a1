"""moremouse.geometry.rotations against a reference twin: SciPy's ``Rotation`` (an independent
implementation; quaternions scalar-last there) and, for Rodrigues' formula, the matrix exponential
of the cross-product matrix. Random rotations of every angle, the zero rotation, tiny angles,
half turns (π), batch shapes, float32, and finite gradients at zero."""

import math

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from moremouse.geometry.rotations import (axis_angle_to_matrix, axis_angle_to_quat, matrix_to_axis_angle,
                                          matrix_to_quat, nearest_axis_angle, orthonormalise, quat_mul,
                                          quat_to_axis_angle, quat_to_matrix, quat_z_to, skew)

RNG = np.random.default_rng(0)


def t64(a) -> torch.Tensor:
    return torch.as_tensor(np.asarray(a), dtype=torch.float64)


def wxyz(q_xyzw: np.ndarray) -> np.ndarray:
    return np.concatenate([q_xyzw[..., 3:], q_xyzw[..., :3]], -1)


def canonical(q: np.ndarray) -> np.ndarray:
    """wxyz with w >= 0 (q and -q are one rotation)."""
    return q * np.where(q[..., :1] < 0, -1.0, 1.0)


def random_rotvecs(n: int, max_angle: float = math.pi) -> np.ndarray:
    axis = RNG.normal(size=(n, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    return axis * RNG.uniform(0, max_angle, size=(n, 1))


#: rotations every test runs through: random ones, tiny angles, the zero rotation, half turns
#: about the coordinate axes and about axes with components of both signs
HALF_TURN_AXES = np.array([[1, 0, 0], [0, 1, 0], [0, 0, 1], [1, -1, 0], [0, 1, -1], [-1, 2, 3]], float)
HALF_TURNS = math.pi * HALF_TURN_AXES / np.linalg.norm(HALF_TURN_AXES, axis=1, keepdims=True)
TINY = np.array([[1e-9, 0, 0], [0, -1e-6, 2e-6], [3e-5, 1e-5, -2e-5], [0, 0, 0]])
ROTVECS = np.concatenate([random_rotvecs(200), TINY, HALF_TURNS])


def test_axis_angle_to_matrix_matches_scipy_and_the_matrix_exponential():
    ours = axis_angle_to_matrix(t64(ROTVECS))
    np.testing.assert_allclose(ours.numpy(), Rotation.from_rotvec(ROTVECS).as_matrix(), atol=1e-12)
    # angles beyond π and several turns are rotations too
    big = random_rotvecs(50, 4 * math.pi)
    np.testing.assert_allclose(axis_angle_to_matrix(t64(big)).numpy(), Rotation.from_rotvec(big).as_matrix(),
                               atol=1e-11)
    np.testing.assert_allclose(ours.numpy(), torch.linalg.matrix_exp(skew(t64(ROTVECS))).numpy(), atol=1e-11)


def test_hand_rotation_and_zero():
    R = axis_angle_to_matrix(torch.tensor([0.0, 0.0, math.pi / 2]))
    assert torch.allclose(R, torch.tensor([[0.0, -1, 0], [1, 0, 0], [0, 0, 1]]), atol=1e-6)
    assert torch.equal(axis_angle_to_matrix(torch.zeros(4, 3)), torch.eye(3).expand(4, 3, 3))
    assert torch.equal(axis_angle_to_quat(torch.zeros(2, 3)), torch.tensor([[1.0, 0, 0, 0]] * 2))
    assert torch.equal(quat_to_axis_angle(torch.tensor([1.0, 0, 0, 0])), torch.zeros(3))
    assert torch.equal(matrix_to_axis_angle(torch.eye(3)), torch.zeros(3))
    assert torch.equal(matrix_to_quat(torch.eye(3)), torch.tensor([1.0, 0, 0, 0]))


def test_matrix_to_axis_angle_matches_scipy_and_is_exact_at_half_turns():
    R = Rotation.from_rotvec(ROTVECS).as_matrix()
    ours = matrix_to_axis_angle(t64(R)).numpy()
    ref = Rotation.from_matrix(R).as_rotvec()
    generic = np.linalg.norm(ROTVECS, axis=1) < math.pi - 1e-6
    np.testing.assert_allclose(ours[generic], ref[generic], atol=1e-9)
    assert (np.linalg.norm(ours, axis=1) <= math.pi + 1e-12).all()
    # at π the axis is defined up to its sign: the vector is ±the true one and the matrix is exact
    half = ours[-len(HALF_TURNS):]
    assert np.allclose(np.minimum(np.abs(half - HALF_TURNS), np.abs(half + HALF_TURNS)), 0, atol=1e-7)
    np.testing.assert_allclose(axis_angle_to_matrix(t64(ours)).numpy(), R, atol=1e-12)


def test_quaternion_conversions_match_scipy():
    rot = Rotation.from_rotvec(ROTVECS)
    q_ref = canonical(wxyz(rot.as_quat()))
    np.testing.assert_allclose(matrix_to_quat(t64(rot.as_matrix())).numpy(), q_ref, atol=1e-12)
    assert (matrix_to_quat(t64(rot.as_matrix()))[:, 0] >= 0).all()
    np.testing.assert_allclose(axis_angle_to_quat(t64(ROTVECS)).numpy(), q_ref, atol=1e-12)  # angles <= π: w >= 0
    np.testing.assert_allclose(quat_to_axis_angle(t64(q_ref))[:-len(HALF_TURNS)].numpy(),
                               rot.as_rotvec()[:-len(HALF_TURNS)], atol=1e-9)
    # quat_to_matrix normalises, and q, -q are one rotation
    scaled = q_ref * RNG.uniform(0.2, 5.0, size=(len(q_ref), 1))
    np.testing.assert_allclose(quat_to_matrix(t64(scaled)).numpy(), rot.as_matrix(), atol=1e-12)
    np.testing.assert_allclose(quat_to_matrix(t64(-q_ref)).numpy(), rot.as_matrix(), atol=1e-12)
    np.testing.assert_allclose(quat_to_axis_angle(t64(-q_ref)).numpy(), quat_to_axis_angle(t64(q_ref)).numpy())


def test_quat_mul_composes_like_scipy():
    a, b = Rotation.from_rotvec(random_rotvecs(100)), Rotation.from_rotvec(random_rotvecs(100))
    qa, qb = (t64(wxyz(r.as_quat())) for r in (a, b))
    ab = quat_mul(qa, qb)
    np.testing.assert_allclose(canonical(ab.numpy()), canonical(wxyz((a * b).as_quat())), atol=1e-12)
    np.testing.assert_allclose(quat_to_matrix(ab).numpy(), a.as_matrix() @ b.as_matrix(), atol=1e-12)
    # broadcasting: one quaternion against a batch
    np.testing.assert_allclose(quat_mul(qa[:1], qb).numpy(), quat_mul(qa[:1].expand(100, 4), qb).numpy())


def test_round_trips_and_product_in_float32():
    """(Formerly the avatar's rotation test.)"""
    torch.manual_seed(0)
    q = torch.nn.functional.normalize(torch.randn(200, 4), dim=-1)
    q = q * torch.where(q[:, :1] < 0, -1.0, 1.0)
    assert torch.allclose(matrix_to_quat(quat_to_matrix(q)), q, atol=1e-5)
    a, b = q[:100], q[100:]
    assert torch.allclose(quat_to_matrix(quat_mul(a, b)), quat_to_matrix(a) @ quat_to_matrix(b), atol=1e-5)
    M = quat_to_matrix(a) * torch.tensor([1.1, 0.9, 1.0])  # a scaled rotation -> its rotation
    assert torch.allclose(orthonormalise(M), quat_to_matrix(a), atol=0.1)
    assert torch.allclose(torch.det(orthonormalise(M)), torch.ones(100), atol=1e-5)
    aa = torch.as_tensor(random_rotvecs(100, 3.0), dtype=torch.float32)  # below π: the vector is unique
    assert torch.allclose(matrix_to_axis_angle(axis_angle_to_matrix(aa)), aa, atol=1e-4)
    assert torch.allclose(quat_to_axis_angle(axis_angle_to_quat(aa)), aa, atol=1e-5)
    assert axis_angle_to_matrix(aa).dtype == matrix_to_quat(quat_to_matrix(q)).dtype == torch.float32


def test_batch_shapes_are_kept():
    aa = t64(random_rotvecs(24)).reshape(2, 3, 4, 3)
    R, q = axis_angle_to_matrix(aa), axis_angle_to_quat(aa)
    assert R.shape == (2, 3, 4, 3, 3) and q.shape == (2, 3, 4, 4)
    assert matrix_to_quat(R).shape == (2, 3, 4, 4) and matrix_to_axis_angle(R).shape == (2, 3, 4, 3)
    assert quat_to_matrix(q).shape == R.shape and quat_to_axis_angle(q).shape == aa.shape
    assert quat_mul(q, q[:1, :1]).shape == q.shape and quat_z_to(aa).shape == q.shape
    assert orthonormalise(R).shape == R.shape and skew(aa).shape == R.shape
    flat = axis_angle_to_matrix(aa.reshape(-1, 3)).reshape(R.shape)
    assert torch.equal(R, flat)
    assert axis_angle_to_matrix(torch.zeros(3)).shape == (3, 3)  # no batch dimension at all


def test_gradients_are_finite_and_correct_at_zero():
    z = torch.zeros(2, 3, dtype=torch.float64, requires_grad=True)
    Rz = axis_angle_to_matrix(z)
    Rz[:, 0, 1].sum().backward()  # R01 = -θ_z to first order
    assert torch.isfinite(z.grad).all() and torch.allclose(z.grad[:, 2], -torch.ones(2, dtype=torch.float64))
    for f in (axis_angle_to_quat, lambda v: matrix_to_axis_angle(axis_angle_to_matrix(v)),
              lambda v: quat_to_axis_angle(axis_angle_to_quat(v))):
        v = torch.zeros(3, dtype=torch.float64, requires_grad=True)
        J = torch.autograd.functional.jacobian(f, v)
        assert torch.isfinite(J).all()
    # the round trips are the identity near zero: their Jacobian is I
    v = torch.zeros(3, dtype=torch.float64)
    for f in (lambda v: matrix_to_axis_angle(axis_angle_to_matrix(v)), lambda v: quat_to_axis_angle(axis_angle_to_quat(v))):
        assert torch.allclose(torch.autograd.functional.jacobian(f, v), torch.eye(3, dtype=torch.float64))


def test_gradients_match_finite_differences():
    aa = t64(random_rotvecs(6, 3.0)).requires_grad_(True)
    assert torch.autograd.gradcheck(axis_angle_to_matrix, (aa,))
    assert torch.autograd.gradcheck(axis_angle_to_quat, (aa,))
    q = t64(RNG.normal(size=(6, 4))).requires_grad_(True)
    assert torch.autograd.gradcheck(quat_to_matrix, (q,))
    assert torch.autograd.gradcheck(lambda a: matrix_to_quat(axis_angle_to_matrix(a)), (aa,))


def test_quat_z_to_is_the_shortest_rotation_onto_each_direction():
    n = RNG.normal(size=(100, 3))
    n = np.concatenate([n / np.linalg.norm(n, axis=1, keepdims=True), [[0, 0, 1.0], [0, 0, -1.0], [1.0, 0, 0]]])
    q = quat_z_to(t64(n))
    R = quat_to_matrix(q).numpy()
    np.testing.assert_allclose(R[..., :, 2], n, atol=1e-12)  # +z goes onto n
    angle = Rotation.from_matrix(R).magnitude()
    np.testing.assert_allclose(angle, np.arccos(np.clip(n[:, 2], -1, 1)), atol=1e-7)  # about an axis ⟂ z and n
    np.testing.assert_allclose(q[-3].numpy(), [1, 0, 0, 0])
    np.testing.assert_allclose(q[-2].numpy(), [0, 1, 0, 0])  # -z: half a turn about x


def test_orthonormalise_is_the_nearest_rotation():
    from scipy.linalg import polar

    R = Rotation.from_rotvec(random_rotvecs(20)).as_matrix()
    M = R + 0.05 * RNG.normal(size=R.shape)
    ours = orthonormalise(t64(M)).numpy()
    ref = np.stack([polar(m)[0] for m in M])  # the orthogonal polar factor (det +1 for these M)
    assert (np.linalg.det(M) > 0).all()
    np.testing.assert_allclose(ours, ref, atol=1e-10)
    mirror = M * np.array([1.0, 1.0, -1.0])  # det < 0: still a rotation out, not a reflection
    assert np.allclose(np.linalg.det(orthonormalise(t64(mirror)).numpy()), 1.0)


def test_nearest_axis_angle_keeps_the_rotation_and_picks_the_spelling_nearest_the_reference():
    aa = t64(random_rotvecs(100))
    ref = -aa * 1.5  # far on the other side: the other spelling (angle 2π - θ, axis flipped) is nearer
    out = nearest_axis_angle(aa, ref)
    np.testing.assert_allclose(axis_angle_to_matrix(out).numpy(), axis_angle_to_matrix(aa).numpy(), atol=1e-12)
    flipped = (out - aa).norm(dim=-1) > 1e-9
    assert bool(((out - ref).norm(dim=-1) <= (aa - ref).norm(dim=-1) + 1e-12).all()) and bool(flipped.any())
    assert torch.equal(nearest_axis_angle(aa, aa), aa)  # already the nearest
    z = torch.zeros(2, 3, dtype=torch.float64)
    assert torch.equal(nearest_axis_angle(z, torch.ones(3, dtype=torch.float64)), z)  # no axis: kept


@pytest.mark.parametrize("f, bad", [(axis_angle_to_matrix, (4, 2)), (axis_angle_to_quat, (4,)),
                                    (quat_to_matrix, (2, 3)), (quat_to_axis_angle, (3,)),
                                    (matrix_to_quat, (3, 4)), (matrix_to_axis_angle, (2, 2)),
                                    (quat_z_to, (2,)), (skew, (4,)), (lambda v: nearest_axis_angle(v, v), (2,))])
def test_wrong_shapes_are_one_clear_error(f, bad):
    with pytest.raises(ValueError, match="trailing dimension"):
        f(torch.zeros(bad))
