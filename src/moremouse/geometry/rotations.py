"""Rotations: the project's one set of conversions between axis-angle vectors, rotation matrices
and unit quaternions (pure torch, batched, any device, differentiable).

Conventions:

* rotation matrices act on column vectors, ``x' = R x``;
* quaternions are ``(w, x, y, z)`` (scalar first, the Gaussian splatter's order) and represent the
  rotation of :func:`quat_to_matrix`; ``q`` and ``-q`` are the same rotation, and the functions
  that return one choose ``w >= 0``;
* an axis-angle vector is ``θ k`` (unit axis ``k``, angle ``θ`` in radians, right-handed); the
  functions that return one give ``θ`` in ``[0, π]``.

Every function takes any number of leading batch dimensions ``...`` and keeps them. Near the zero
rotation the axis-angle functions switch to Taylor expansions, so their values and gradients are
finite (and exact to float precision) at exactly zero. ``tests/test_rotations.py`` checks every
function against SciPy's independent implementation (``scipy.spatial.transform.Rotation``).
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import Tensor

#: below this squared angle (rad²) the axis-angle functions use their Taylor expansions
SMALL_ANGLE2 = 1e-8


def _need_last(t: Tensor, n: int, what: str) -> None:
    if t.shape[-1:] != (n,):
        raise ValueError(f"{what} tensors need a trailing dimension of {n}, got shape {tuple(t.shape)}")


def _need_matrix(R: Tensor) -> None:
    if R.shape[-2:] != (3, 3):
        raise ValueError(f"rotation matrices need trailing dimensions (3, 3), got shape {tuple(R.shape)}")


def skew(v: Tensor) -> Tensor:
    """Cross-product matrix: (...,3) vectors ``v`` -> (...,3,3) ``[v]_×`` with ``[v]_× u = v × u``."""
    _need_last(v, 3, "skew: vector")
    x, y, z = v.unbind(-1)
    o = torch.zeros_like(x)
    return torch.stack([o, -z, y, z, o, -x, -y, x, o], dim=-1).reshape(*v.shape[:-1], 3, 3)


def axis_angle_to_matrix(aa: Tensor) -> Tensor:
    """Rodrigues' formula: (...,3) axis-angle ``θ k`` -> (...,3,3) rotation matrices.

    ``R = I + sin(θ)/θ · K + (1 - cos θ)/θ² · K²`` with ``K = [θ k]_×``; both coefficients use
    their Taylor expansions below :data:`SMALL_ANGLE2`.
    """
    _need_last(aa, 3, "axis-angle")
    th2 = (aa * aa).sum(-1, keepdim=True)[..., None]  # (...,1,1)
    small = th2 < SMALL_ANGLE2
    th2_safe = torch.where(small, torch.ones_like(th2), th2)
    th = th2_safe.sqrt()
    a = torch.where(small, 1.0 - th2 / 6.0, torch.sin(th) / th)
    b = torch.where(small, 0.5 - th2 / 24.0, (1.0 - torch.cos(th)) / th2_safe)
    K = skew(aa)
    eye = torch.eye(3, dtype=aa.dtype, device=aa.device).expand(K.shape)
    return eye + a * K + b * (K @ K)


def axis_angle_to_quat(aa: Tensor) -> Tensor:
    """(...,3) axis-angle ``θ k`` -> (...,4) unit quaternions ``(cos θ/2, sin(θ/2) k)`` (wxyz).

    ``w`` is negative for θ > π (no sign flip here, so the map stays smooth in ``aa``)."""
    _need_last(aa, 3, "axis-angle")
    th2 = (aa * aa).sum(-1, keepdim=True)
    small = th2 < SMALL_ANGLE2
    th = torch.where(small, torch.ones_like(th2), th2).sqrt()
    k = torch.where(small, 0.5 - th2 / 48.0, torch.sin(th / 2) / th)
    w = torch.where(small, 1.0 - th2 / 8.0, torch.cos(th / 2))
    return torch.cat([w, aa * k], -1)


def quat_to_axis_angle(q: Tensor) -> Tensor:
    """(...,4) unit quaternions (wxyz) -> (...,3) axis-angle with the angle in [0, π].

    ``q`` and ``-q`` give the same vector; finite gradient at the identity."""
    _need_last(q, 4, "quaternion")
    q = q * torch.where(q[..., :1] < 0, -1.0, 1.0)
    w, v = q[..., :1], q[..., 1:]
    s2 = (v * v).sum(-1, keepdim=True)
    small = s2 < 1e-10  # sin²(θ/2) ≈ θ²/4
    s = torch.where(small, torch.ones_like(s2), s2).sqrt()
    wc = w.clamp_min(1e-6)
    # θ / sin(θ/2) = 2 atan2(s, w) / s; near s = 0: 2/w · (1 - s²/(3w²))
    f = torch.where(small, 2.0 / wc * (1.0 - s2 / (3.0 * wc * wc)), 2.0 * torch.atan2(s, w) / s)
    return v * f


def quat_to_matrix(q: Tensor) -> Tensor:
    """(...,4) quaternions (wxyz; normalised here, so any non-zero scale works) -> (...,3,3)."""
    _need_last(q, 4, "quaternion")
    q = q / q.norm(dim=-1, keepdim=True).clamp_min(1e-12)
    w, x, y, z = q.unbind(-1)
    R = torch.stack([
        1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
        2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
        2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y),
    ], -1)
    return R.reshape(q.shape[:-1] + (3, 3))


def matrix_to_quat(R: Tensor) -> Tensor:
    """(...,3,3) rotation matrices -> (...,4) unit quaternions (wxyz) with ``w >= 0``.

    Shepperd's method: each of the four rows below equals ``4 q_i · q`` for one component ``q_i``;
    the row of the largest ``|q_i|`` (largest norm) is normalised, so no row with a small divisor
    is ever used and π rotations (w = 0) are as exact as any other.
    """
    _need_matrix(R)
    m00, m01, m02 = R[..., 0, 0], R[..., 0, 1], R[..., 0, 2]
    m10, m11, m12 = R[..., 1, 0], R[..., 1, 1], R[..., 1, 2]
    m20, m21, m22 = R[..., 2, 0], R[..., 2, 1], R[..., 2, 2]
    rows = torch.stack([
        torch.stack([1 + m00 + m11 + m22, m21 - m12, m02 - m20, m10 - m01], -1),  # 4w · q
        torch.stack([m21 - m12, 1 + m00 - m11 - m22, m01 + m10, m02 + m20], -1),  # 4x · q
        torch.stack([m02 - m20, m01 + m10, 1 - m00 + m11 - m22, m12 + m21], -1),  # 4y · q
        torch.stack([m10 - m01, m02 + m20, m12 + m21, 1 - m00 - m11 + m22], -1),  # 4z · q
    ], -2)  # (...,4,4)
    best = rows.norm(dim=-1).argmax(-1)  # (...)
    q = torch.gather(rows, -2, best[..., None, None].expand(*best.shape, 1, 4)).squeeze(-2)
    q = q / q.norm(dim=-1, keepdim=True).clamp_min(1e-12)
    return torch.where(q[..., :1] < 0, -q, q)


def matrix_to_axis_angle(R: Tensor) -> Tensor:
    """(...,3,3) rotation matrices -> (...,3) axis-angle with the angle in [0, π] (through
    :func:`matrix_to_quat`, so it is exact at π too, where the axis is defined up to its sign)."""
    return quat_to_axis_angle(matrix_to_quat(R))


def nearest_axis_angle(aa: Tensor, ref: Tensor) -> Tensor:
    """(...,3) axis-angle ``aa`` and (...,3) references (broadcast) -> per vector, whichever of ``aa``
    and its other spelling of the same rotation, ``aa - 2π·aa/|aa|``, lies nearer ``ref`` (for
    continuity near π, e.g. with a body's rest θ); zero rotations are kept as they are."""
    _need_last(aa, 3, "axis-angle")
    ang = aa.norm(dim=-1, keepdim=True)
    alt = aa - 2 * math.pi * aa / ang.clamp_min(1e-12)
    pick = ((alt - ref).norm(dim=-1) < (aa - ref).norm(dim=-1)) & (ang[..., 0] > 1e-6)
    return torch.where(pick[..., None], alt, aa)


def quat_mul(a: Tensor, b: Tensor) -> Tensor:
    """Hamilton product ``a ⊗ b`` of (...,4) wxyz quaternions (broadcast): the rotation ``b``
    first, then ``a``, i.e. ``quat_to_matrix(a ⊗ b) = quat_to_matrix(a) @ quat_to_matrix(b)``."""
    _need_last(a, 4, "quaternion")
    _need_last(b, 4, "quaternion")
    aw, ax, ay, az = a.unbind(-1)
    bw, bx, by, bz = b.unbind(-1)
    return torch.stack([aw * bw - ax * bx - ay * by - az * bz,
                        aw * bx + ax * bw + ay * bz - az * by,
                        aw * by - ax * bz + ay * bw + az * bx,
                        aw * bz + ax * by - ay * bx + az * bw], -1)


def quat_z_to(directions: Tensor) -> Tensor:
    """(...,3) unit vectors ``n`` -> (...,4) wxyz quaternions of the shortest rotation taking +z
    onto ``n`` (for ``n = -z``, which has no unique one: half a turn about x)."""
    _need_last(directions, 3, "direction")
    n = directions
    w = 1.0 + n[..., 2]
    q = torch.stack([w, -n[..., 1], n[..., 0], torch.zeros_like(w)], -1)
    flip = w < 1e-6
    half_x = torch.tensor([0.0, 1.0, 0.0, 0.0], dtype=q.dtype, device=q.device)
    return F.normalize(torch.where(flip[..., None], half_x, q), dim=-1)


def orthonormalise(M: Tensor) -> Tensor:
    """(...,3,3) matrices (e.g. blended skinning transforms' linear parts) -> the nearest rotations
    in the Frobenius norm: the polar factor ``U·diag(1, 1, ±1)·Vᵀ`` of the SVD, det +1."""
    _need_matrix(M)
    U, _, Vh = torch.linalg.svd(M)
    det = torch.det(U @ Vh)
    D = torch.ones_like(M[..., 0])
    D[..., 2] = torch.where(det < 0, -1.0, 1.0)
    return (U * D[..., None, :]) @ Vh


__all__ = ["SMALL_ANGLE2", "axis_angle_to_matrix", "axis_angle_to_quat", "matrix_to_axis_angle", "matrix_to_quat",
           "nearest_axis_angle", "orthonormalise", "quat_mul", "quat_to_axis_angle", "quat_to_matrix", "quat_z_to", "skew"]
