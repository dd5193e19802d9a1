"""Quaternion helpers for the avatar (wxyz, the splatter's convention)."""

from __future__ import annotations

import torch
from torch import Tensor

from ..body.lbs import quat_mul  # re-exported: the avatar's callers import it from here


def rotmat_to_quat(R: Tensor) -> Tensor:
    """(...,3,3) rotation matrices -> (...,4) unit quaternions wxyz with w >= 0 (Shepperd's method:
    the largest of w, x, y, z is computed from the diagonal, the others from off-diagonal sums)."""
    m00, m11, m22 = R[..., 0, 0], R[..., 1, 1], R[..., 2, 2]
    tr = m00 + m11 + m22
    cand = torch.stack([1 + tr, 1 + m00 - m11 - m22, 1 - m00 + m11 - m22, 1 - m00 - m11 + m22], -1)
    best = cand.argmax(-1)
    r = (cand.clamp_min(1e-12)).sqrt()  # (...,4): 2·|q_k| for each candidate k
    d21, d02, d10 = R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]
    s21, s02, s10 = R[..., 2, 1] + R[..., 1, 2], R[..., 0, 2] + R[..., 2, 0], R[..., 1, 0] + R[..., 0, 1]
    q0 = torch.stack([r[..., 0], d21 / r[..., 0], d02 / r[..., 0], d10 / r[..., 0]], -1)
    q1 = torch.stack([d21 / r[..., 1], r[..., 1], s10 / r[..., 1], s02 / r[..., 1]], -1)
    q2 = torch.stack([d02 / r[..., 2], s10 / r[..., 2], r[..., 2], s21 / r[..., 2]], -1)
    q3 = torch.stack([d10 / r[..., 3], s02 / r[..., 3], s21 / r[..., 3], r[..., 3]], -1)
    q = torch.stack([q0, q1, q2, q3], -2)  # (...,4 candidates,4)
    q = torch.gather(q, -2, best[..., None, None].expand(*best.shape, 1, 4)).squeeze(-2) / 2
    q = q * torch.where(q[..., :1] < 0, -1.0, 1.0)
    return q / q.norm(dim=-1, keepdim=True).clamp_min(1e-12)


def orthonormalise(M: Tensor) -> Tensor:
    """(...,3,3) blended linear parts -> nearest rotations (polar factor U·Vᵀ of the SVD, det +1)."""
    U, _, Vh = torch.linalg.svd(M)
    det = torch.det(U @ Vh)
    D = torch.ones_like(M[..., 0])
    D[..., 2] = torch.where(det < 0, -1.0, 1.0)
    return (U * D[..., None, :]) @ Vh


__all__ = ["orthonormalise", "quat_mul", "rotmat_to_quat"]
