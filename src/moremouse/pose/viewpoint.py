"""Viewpoint of the input camera in the animal's canonical frame: bins, soft labels, decoding.

Canonical (scene) frame: z up, the animal centred at the origin facing -y with its left side on +x
(Ψ_g reset, :class:`moremouse.data.sources.MeshBodySource`). A viewpoint is the camera's
world-to-camera rotation R (3,3, OpenCV axes) for a camera on the dense-view sphere looking at the
origin. It factors into the *direction* d of the camera centre (unit (3,), ``C = radius · d``) and
a *roll* φ about the optical axis: ``R = Rz(φ) · look_at(d)``, where ``look_at`` keeps world z up
in the image (:func:`moremouse.cameras.rigs.look_at`).

The estimator classifies d over ``num_bins`` near-uniform directions (a Fibonacci lattice) with
soft von Mises–Fisher labels, which keeps the two modes of an ambiguous silhouette apart instead of
averaging them, and regresses (cos φ, sin φ).
"""

from __future__ import annotations

import math
from typing import Tuple

import torch
import torch.nn.functional as F
from torch import Tensor

from ..cameras.rigs import fibonacci_sphere, look_at


def direction_bins(num_bins: int) -> Tensor:
    """(N,3) unit bin directions (Fibonacci lattice, no forced poles)."""
    return fibonacci_sphere(int(num_bins), include_poles=False)


def soft_labels(directions: Tensor, bins: Tensor, sigma_deg: float) -> Tensor:
    """(B,N) target distribution over ``bins`` (N,3) for true ``directions`` (B,3): a von
    Mises–Fisher kernel of width ``sigma_deg`` (κ = 1/σ²), normalised."""
    kappa = 1.0 / math.radians(sigma_deg) ** 2
    logits = kappa * (F.normalize(directions, dim=-1) @ bins.t() - 1.0)
    return torch.softmax(logits, dim=-1)


def decode_direction(logits: Tensor, bins: Tensor, window_deg: float = 30.0) -> Tensor:
    """(B,3) unit direction from bin ``logits`` (B,N): the probability-weighted mean of the bins
    within ``window_deg`` of the most likely one (one mode, not the mean of all of them)."""
    p = torch.softmax(logits, dim=-1)
    top = bins[p.argmax(-1)]                                   # (B,3)
    near = (top @ bins.t()) >= math.cos(math.radians(window_deg))
    d = (p * near).unsqueeze(-1).mul(bins.unsqueeze(0)).sum(1)
    return F.normalize(d, dim=-1)


def roll_matrix(phi: Tensor) -> Tensor:
    """(B,3,3) rotation by ``phi`` (B,) radians about the camera's optical (z) axis."""
    c, s = torch.cos(phi), torch.sin(phi)
    z, o = torch.zeros_like(phi), torch.ones_like(phi)
    return torch.stack([c, -s, z, s, c, z, z, z, o], -1).reshape(*phi.shape, 3, 3)


def viewpoint_rotation(direction: Tensor, roll: Tensor) -> Tensor:
    """(B,3,3) world-to-camera R of cameras at ``direction`` (B,3) with ``roll`` (B,) radians."""
    R0, _ = look_at(F.normalize(direction, dim=-1))
    return roll_matrix(roll) @ R0


def split_viewpoint(R: Tensor) -> Tuple[Tensor, Tensor]:
    """Inverse of :func:`viewpoint_rotation` for cameras looking at the origin: (direction (B,3),
    roll (B,)) of world-to-camera rotations ``R`` (B,3,3)."""
    d = -R[:, 2, :]                                            # optical axis points at the origin
    R0, _ = look_at(d)
    Q = R @ R0.transpose(1, 2)                                 # = roll_matrix(φ)
    return d, torch.atan2(Q[:, 1, 0], Q[:, 0, 0])


def angle_between(Ra: Tensor, Rb: Tensor) -> Tensor:
    """(B,) geodesic angle in degrees between rotations (B,3,3)."""
    M = Ra @ Rb.transpose(-1, -2)
    cos = ((M.diagonal(dim1=-2, dim2=-1).sum(-1) - 1) / 2).clamp(-1, 1)
    return torch.rad2deg(torch.acos(cos))


def azimuth_elevation(direction: Tensor) -> Tuple[Tensor, Tensor]:
    """(azimuth, elevation) in degrees of camera directions (B,3) (azimuth 0 = +x, the left side)."""
    d = F.normalize(direction, dim=-1)
    return torch.rad2deg(torch.atan2(d[:, 1], d[:, 0])), torch.rad2deg(torch.asin(d[:, 2].clamp(-1, 1)))


__all__ = ["direction_bins", "soft_labels", "decode_direction", "roll_matrix", "viewpoint_rotation",
           "split_viewpoint", "angle_between", "azimuth_elevation"]
