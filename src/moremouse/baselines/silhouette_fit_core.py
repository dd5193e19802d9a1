"""Optimisation core of the silhouette-fitted template (baseline ``silhouette_fit``).

The body's rest shape is posed by a few *group* joint angles: one (pitch, yaw, ...) angle per joint
group (``body.joint_groups()``: spine, neck, tail, ...), spread evenly over the group's joints as
canonical-frame deltas (the convention of the synthetic pose prior, :mod:`moremouse.body.pose_behaviours`:
pitch about x, roll about y, yaw about z, each joint's ``R_local = exp(Pᵀ δ) · R_rest`` with P its
parent's rest frame) and bounded by that prior's joint limits. The posed mesh is centred like the
dataset's scene source and moved by a similarity ``X = s · R · X_local + t`` in the scene frame.
All of it goes through the body's own forward (FK + LBS); the silhouette is the project's soft mesh
renderer's alpha.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Optional, Sequence

import numpy as np
import torch
from torch import Tensor

from ..body.base import BodyModel, PoseParams
from ..body.lbs import skin_vertices
from ..body.pose_behaviours import joint_limits
from ..errors import ConfigError
from ..geometry.rotations import axis_angle_to_matrix, axis_angle_to_quat, quat_mul, quat_to_axis_angle

#: canonical-frame delta components (pose prior convention)
AXES = ("pitch", "roll", "yaw")


class JointAngles:
    """Group joint angles ``a`` (B,G,A) <-> θ (B,J,3) of a body.

    ``a = lo + (hi - lo) · sigmoid(k u + b)`` from unconstrained ``u`` (u = 0 is the rest pose and
    da/du = 1 there): ``[lo, hi]`` is the group's size times the tightest per-joint limit of the pose
    prior among its joints, so every joint stays inside its limits.
    Args: body; groups: names from ``body.joint_groups()``; axes: names from :data:`AXES`.
    """

    def __init__(self, body: BodyModel, groups: Sequence[str], axes: Sequence[str]) -> None:
        known = body.joint_groups() if hasattr(body, "joint_groups") else {}
        bad = [g for g in groups if not known.get(g)]
        if bad:
            raise ConfigError(f"silhouette_fit: joint group(s) {bad} not in the body (groups with joints: "
                              f"{', '.join(k for k, v in known.items() if v)})")
        if any(a not in AXES for a in axes) or len(set(axes)) != len(axes):
            raise ConfigError(f"silhouette_fit: axes must be distinct names from {AXES}, got {list(axes)}")
        J = body.num_joints
        self.groups, self.axes = list(groups), [AXES.index(a) for a in axes]
        lim = torch.as_tensor(joint_limits(known, J), dtype=torch.float32)  # (J,3,2)
        member = torch.zeros(len(groups), J)
        lo, hi = torch.zeros(len(groups), len(axes)), torch.zeros(len(groups), len(axes))
        for g, name in enumerate(groups):
            ids = torch.as_tensor(sorted(set(known[name])))
            member[g, ids] = 1.0 / len(ids)
            sel = lim[ids][:, self.axes]  # (n,A,2)
            lo[g], hi[g] = len(ids) * sel[..., 0].amax(0), len(ids) * sel[..., 1].amin(0)
        if not bool(((lo < 0) & (hi > 0)).all()):
            raise ConfigError("silhouette_fit: a joint group's limits do not contain the rest pose")
        G_rest_rot = torch.linalg.inv(body.G_rest_inv.detach().double())[:, :3, :3].float()
        par = body.parents.cpu()
        P = torch.where((par >= 0)[:, None, None], G_rest_rot[par.clamp_min(0)], torch.eye(3))
        self.member, self.lo, self.hi, self.P = member, lo, hi, P
        frac = -lo / (hi - lo)
        self.gain, self.bias = 1.0 / ((hi - lo) * frac * (1 - frac)), torch.logit(frac)
        self.touched = (member > 0).any(0).nonzero().squeeze(1)  # joints whose θ changes
        self.rest_theta = body.rest_theta.detach().float().cpu()
        self.q_rest = axis_angle_to_quat(self.rest_theta[self.touched])

    @property
    def shape(self):
        return len(self.groups), len(self.axes)

    def angles(self, u: Tensor) -> Tensor:
        """(B,G,A) unconstrained -> (B,G,A) group angles (radians); u = 0 gives 0."""
        return self.lo + (self.hi - self.lo) * torch.sigmoid(self.gain * u + self.bias)

    def deltas(self, u: Tensor) -> Tensor:
        """(B,G,A) -> (B,J,3) per-joint canonical-frame delta rotations (axis-angle)."""
        d = torch.einsum("bga,gj->bja", self.angles(u), self.member)
        out = d.new_zeros(d.shape[0], d.shape[1], 3)
        return out.index_copy(2, torch.as_tensor(self.axes), d)

    def theta(self, u: Tensor) -> Tensor:
        """(B,G,A) -> (B,J,3) body θ: the rest θ with ``R = exp(Pᵀ δ) · R_rest`` on the touched joints."""
        ids = self.touched
        d = self.deltas(u)[:, ids]  # (B,n,3)
        local = torch.einsum("nji,bnj->bni", self.P[ids], d)  # Pᵀ δ
        th = quat_to_axis_angle(quat_mul(axis_angle_to_quat(local), self.q_rest.expand(d.shape[0], -1, -1)))
        base = self.rest_theta.expand(u.shape[0], -1, -1)
        return base.index_copy(1, ids, th)


class PosedTemplate:
    """The dataset's template posed by θ, centred like the scene source, in scene units.

    Args:
        body: the body the mesh comes from (may be a coarser proxy of ``reference`` with its joints).
        reference: the dataset's body; with ``center="centroid"`` its posed vertex mean is subtracted
            (exact for LBS from per-joint weight moments, so a proxy lands where the full mesh does).
        center, mm_to_unit: as the scene source (``mesh_body``).
    """

    def __init__(self, body: BodyModel, reference: BodyModel, center: str, mm_to_unit: float) -> None:
        if body.num_joints != reference.num_joints or not torch.equal(body.parents, reference.parents):
            raise ConfigError(f"silhouette_fit: fit_body has another skeleton ({body.num_joints} joints) than the "
                              f"dataset's body ({reference.num_joints}); use a body with the same joints")
        if center not in ("origin", "centroid"):
            raise ConfigError(f"center must be 'origin' or 'centroid', got {center!r}")
        self.body, self.center, self.mm_to_unit = body, center, float(mm_to_unit)
        w, v = reference.skin_weights.detach(), reference.rest_vertices.detach()
        hom = torch.cat([v, torch.ones_like(v[:, :1])], 1)  # (V,4)
        self.moments = (w.t() @ hom) / v.shape[0]  # (J,4): mean over vertices of w_vj [v;1]

    def vertices(self, theta: Tensor, subset: Optional[Tensor] = None) -> Tensor:
        """(B,J,3) θ -> (B,V,3) local vertices (Ψ_g = identity, centred, scene units); with ``subset``
        (S,) vertex ids only those (B,S,3), skinned alone (the body's FK, then LBS of S vertices)."""
        B, body = theta.shape[0], self.body
        ref = body.rest_vertices
        params = PoseParams(theta=theta, bone_lengths=ref.new_zeros(B, body.num_bone_params),
                            rotation=ref.new_zeros(B, 3), translation=ref.new_zeros(B, 3), scale=ref.new_ones(B, 1))
        if subset is not None and hasattr(body, "world_transforms"):
            A = body.world_transforms(params) @ body.G_rest_inv
            verts = skin_vertices(A, ref[subset], body.skin_weights[subset])
        else:
            out = body(params)
            verts, A = (out.vertices if subset is None else out.vertices[:, subset]), out.transforms
        if self.center == "centroid":
            c = torch.einsum("bjrc,jc->br", A[:, :, :3, :], self.moments)
            verts = verts - c[:, None, :]
        return verts * self.mm_to_unit


def place(local: Tensor, R: Tensor, t: Tensor, log_s: Tensor) -> Tensor:
    """(B,V,3) local vertices, (B,3,3) R, (B,3) t, (B,1) log-scale -> (B,V,3) ``s R X + t``."""
    return torch.exp(log_s)[:, :, None] * torch.einsum("bij,bvj->bvi", R, local) + t[:, None, :]


@dataclass
class SilhouetteFitOptions:
    """Knobs of :class:`SilhouetteFitter` (see ``docs/silhouette_fit.md``; all ours)."""

    num_yaws: int = 8
    pitches: Sequence[float] = (0.0,)
    steps: Sequence[int] = (40, 20, 30)
    resolutions: Sequence[int] = (0, 32, 64)  # 0: chamfer term only, no rendering
    keep: Any = (3, 1)  # candidates carried into each later stage (or one int for all)
    lr: float = 0.03
    soft_sigma: float = 0.5
    chamfer_weight: float = 0.0  # in the rendered stages; the chamfer-only stage uses weight 1
    chamfer_points: int = 256
    scale_weight: float = 0.01
    depth_weight: float = 0.1
    rotation_weight: float = 0.1
    rotation_scale: float = 0.2  # radians: the robust rotation prior is quadratic within about this angle
    pose_weight: float = 0.01
    anchor: Optional[Sequence[float]] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        self.steps, self.resolutions = [int(s) for s in self.steps], [int(r) for r in self.resolutions]
        self.pitches = [float(p) for p in self.pitches]
        if not self.steps or len(self.steps) != len(self.resolutions) or min(self.steps) < 0:
            raise ConfigError(f"silhouette_fit: steps {self.steps} and resolutions {self.resolutions} need one "
                              "non-negative step count per resolution")
        keep = [int(self.keep)] * (len(self.steps) - 1) if isinstance(self.keep, (int, float)) else list(self.keep)
        if len(keep) != len(self.steps) - 1 or (keep and min(keep) < 1):
            raise ConfigError(f"silhouette_fit: keep needs one count >= 1 per stage after the first "
                              f"({len(self.steps) - 1}), got {self.keep!r}")
        self.keep = [int(k) for k in keep]
        if any(0 < r < 4 or r < 0 for r in self.resolutions) or self.num_yaws < 1 or not self.pitches:
            raise ConfigError("silhouette_fit: resolutions must be 0 (chamfer only) or >= 4, num_yaws >= 1, "
                              "pitches non-empty")
        if (self.lr <= 0 or self.soft_sigma <= 0 or self.chamfer_points < 1
                or not 0 < self.rotation_scale <= math.pi):
            raise ConfigError("silhouette_fit: lr, soft_sigma and chamfer_points must be > 0, rotation_scale in (0, π]")
        if min(self.chamfer_weight, self.scale_weight, self.depth_weight, self.rotation_weight, self.pose_weight) < 0:
            raise ConfigError("silhouette_fit: loss weights must be >= 0")
        if self.anchor is not None and len(self.anchor) != 3:
            raise ConfigError(f"silhouette_fit: anchor must be [x, y, z] or null, got {self.anchor!r}")


def initial_rotations(num_yaws: int, pitches: Sequence[float]) -> Tensor:
    """(num_yaws · len(pitches), 3, 3) ``R_z(2πk/num_yaws) · R_x(pitch)`` (scene z is up)."""
    rows = [[0.0, 0.0, 2 * math.pi * k / num_yaws] for k in range(num_yaws)]
    Rz = axis_angle_to_matrix(torch.tensor(rows))
    Rx = axis_angle_to_matrix(torch.tensor([[float(p), 0.0, 0.0] for p in pitches]))
    return (Rz[:, None] @ Rx[None]).reshape(-1, 3, 3)


def chamfer(uv: Tensor, pts: Tensor) -> Tensor:
    """Symmetric 2-D chamfer: (B,N,2) points, (P,2) targets -> (B,) mean nearest distance both ways.
    Nearest pairs are found without gradient; the distances of those pairs carry it."""
    with torch.no_grad():
        D = torch.cdist(uv, pts.expand(uv.shape[0], -1, -1))
        i_uv, i_pts = D.argmin(2), D.argmin(1)  # (B,N) into pts, (B,P) into uv
    d1 = ((uv - pts[i_uv]).pow(2).sum(-1) + 1e-12).sqrt()
    d2 = ((uv.gather(1, i_pts[..., None].expand(-1, -1, 2)) - pts).pow(2).sum(-1) + 1e-12).sqrt()
    return d1.mean(1) + d2.mean(1)


def mask_points(fg: Tensor, max_points: int) -> Tensor:
    """(H,W) bool -> (P,2) pixel centres (x, y) of at most ``max_points`` foreground pixels (even stride)."""
    idx = fg.nonzero().float()
    if idx.shape[0] > max_points:
        idx = idx[torch.as_tensor(np.linspace(0, idx.shape[0] - 1, max_points).round(), dtype=torch.long)]
    return idx.flip(1) + 0.5


__all__ = ["AXES", "SilhouetteFitOptions", "chamfer", "JointAngles", "PosedTemplate", "initial_rotations", "mask_points",
           "place"]
