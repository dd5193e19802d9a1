"""Fit a body model's Ψ = {θ, B, r, t, s} to 3D keypoints, many frames at once (issue #20 §3; ours).

The body's 22-keypoint regressor (``BodyOutput.keypoints``: MAMMAL's ``keypoint22_mapper.json``,
the procedural mouse's joint means) is matched to labelled 3D keypoints with missing entries (NaN).
All frames are fitted in one batched problem; they are independent except for the body *shape*,
which is shared by default (one animal): the bone-length parameters B and the global scale s.

Objective, summed over frames (mm², float64)::

    Σ_k ρ_σ(|kp_k(Ψ) − y_k|²)           robust (Cauchy) data term over the visible keypoints,
                                         ρ_σ(x) = σ² log(1 + x/σ²)
  + pose_weight  · Σ_j |δ_j|²            L2 pose prior on the canonical deltas (rad²; stage 4: learnt)
  + limit_weight · Σ_j |viol_j|²         soft joint limits: the synthetic prior's limits × limit_scale
  + floor_weight · Σ_j relu(floor − z_j)²  no joint below the floor (world z, mm; every joint, toe
                                         tips included)
  + bone_weight  · Σ_g b_g²              bone-length prior (shared B)

Local rotations are the canonical deltas of :mod:`moremouse.body.fit_mesh` (R_local,j =
P_jᵀ · exp(δ_j) · P_j · R_rest,j, δ = 0 the rest pose). Joints whose rotation moves no keypoint
(digits, tongue, the last tail joint, ...) are held at δ = 0, so they stay at rest instead of
drifting. The root's delta is held at 0 during the fit (the global rotation r carries the whole
orientation); afterwards :func:`heading_only_global` moves the body's tilt into the root joint,
so that Ψ_g = {yaw-only r, t, s} and Ψ_l = {θ, B} holds the gravity-aligned posture (a rearing
mouse stays upright when Ψ_g is reset, as the dense-view data does).

Coarse to fine, L-BFGS with strong-Wolfe line search, no random numbers:
(0) per-frame closed-form similarity (Umeyama) of the rest keypoints to the visible labels, scale
shared (median); (1) r, t, s; (2) + the trunk joints (root-to-head chain); (3) + every keypoint-
moving joint and B; (4) as (3), with the L2 pose prior replaced by one learnt from stage 3's fit of
all frames (diagonal Gaussian of each delta component, ``data_prior_weight``): a keypoint missing in
one frame then follows the posture of the others rather than the rest pose (on the DANNCE labels,
keypoints hidden on purpose are predicted to a median 6.2 mm instead of 8.3 mm for the procedural
body, 5.7 instead of 9.3 for MAMMAL; docs/real_poses.md). The robust scale σ shrinks over the stages.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, fields
from typing import Dict, List, Optional, Tuple

import numpy as np
import torch
from torch import Tensor

from ..errors import ConfigError, InputError
from ..geometry.rotations import axis_angle_to_matrix, matrix_to_axis_angle
from .base import PoseParams
from .fit_mesh import run_lbfgs, theta_nearest_rest
from .lbs import forward_kinematics, skin_vertices, tree_levels


@dataclass
class KeypointFitOptions:
    """Fit settings (all ours).

    Attributes:
        iterations: L-BFGS iterations of the stages (global, trunk, all).
        robust_mm: Cauchy scale σ (mm) of each stage.
        pose_weight: weight of Σ_j |δ_j|² (rad²) against the data term (mm²).
        limit_weight: weight of the squared joint-limit violation (rad²).
        limit_scale: the synthetic prior's joint limits (:func:`~moremouse.body.pose_behaviours.joint_limits`)
            widened by this factor (real poses range further than the synthetic behaviours).
        floor_weight: weight of Σ_j relu(floor_z − z_j)² (mm²); 0 turns the floor term off.
        floor_z: floor height in the target's world frame (mm; DANNCE: 0).
        bone_weight: weight of Σ_g b_g².
        shared_shape: one B and one s for all frames (one animal); else per frame.
        data_prior_weight: > 0 adds a last stage whose pose prior is learnt from the fit itself: the
            L2 term is replaced by data_prior_weight · Σ_j Σ_c (δ_jc − μ_jc)² / v_jc with μ, v the mean
            and variance of each delta component over the frames after stage 3 (v ≥ data_prior_min_rad²),
            so unlabelled keypoints follow the animal's usual posture instead of the rest pose.
            Needs at least 8 frames (else skipped).
        data_prior_iterations: L-BFGS iterations of that stage.
        data_prior_min_rad: lower bound of the learnt per-component standard deviation (rad).
        history: L-BFGS history size.
    """

    iterations: Tuple[int, int, int] = (60, 200, 800)
    robust_mm: Tuple[float, float, float] = (30.0, 15.0, 10.0)
    pose_weight: float = 10.0
    limit_weight: float = 1000.0
    limit_scale: float = 2.0
    floor_weight: float = 1.0
    floor_z: float = 0.0
    bone_weight: float = 10.0
    shared_shape: bool = True
    data_prior_weight: float = 1.0
    data_prior_iterations: int = 800
    data_prior_min_rad: float = 0.1
    history: int = 30

    @staticmethod
    def from_dict(d: Optional[dict]) -> "KeypointFitOptions":
        d = dict(d or {})
        known = [f.name for f in fields(KeypointFitOptions)]
        unknown = sorted(set(d) - set(known))
        if unknown:
            raise ConfigError(f"keypoint fit: unknown option{'s' if len(unknown) > 1 else ''} {', '.join(unknown)}; "
                              f"known: {', '.join(known)}")
        o = KeypointFitOptions(**d)
        its, rob = tuple(int(i) for i in o.iterations), tuple(float(r) for r in o.robust_mm)
        if len(its) != 3 or min(its) < 0:
            raise ConfigError(f"fit.iterations must be three integers >= 0 (global, trunk, all), got {o.iterations}")
        if len(rob) != 3 or not min(rob) > 0:
            raise ConfigError(f"fit.robust_mm must be three numbers > 0 (global, trunk, all), got {o.robust_mm}")
        for k in ("pose_weight", "limit_weight", "floor_weight", "bone_weight", "data_prior_weight"):
            if not float(getattr(o, k)) >= 0:
                raise ConfigError(f"fit.{k} must be a number >= 0, got {getattr(o, k)!r}")
        if not float(o.data_prior_min_rad) > 0 or int(o.data_prior_iterations) < 0:
            raise ConfigError(f"fit.data_prior_min_rad must be > 0 and fit.data_prior_iterations >= 0, got "
                              f"{o.data_prior_min_rad}, {o.data_prior_iterations}")
        if not float(o.limit_scale) > 0 or int(o.history) < 1:
            raise ConfigError(f"fit.limit_scale must be > 0 and fit.history >= 1, got {o.limit_scale}, {o.history}")
        o.iterations, o.robust_mm = its, rob
        return o

    def as_dict(self) -> dict:
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(self).items()}


def keypoint_joints(body) -> np.ndarray:
    """(J,) bool: joints whose rotation moves at least one keypoint of the body's regressor
    (strict ancestors of a keypoint joint; a joint skinning a keypoint vertex and its ancestors)."""
    par = body.parents.cpu().numpy()
    kj = body.kp_joint.detach().cpu().numpy()
    kv = body.kp_vert.detach().cpu().numpy()
    W = body.skin_weights.detach().cpu().numpy()
    moves = np.zeros(len(par), dtype=bool)

    def ancestors(j, include_self):
        if include_self:
            moves[j] = True
        j = par[j]
        while j >= 0:
            moves[j] = True
            j = par[j]

    for j in np.nonzero(kj.sum(0) > 0)[0]:
        ancestors(int(j), include_self=False)
    verts = np.nonzero(kv.sum(0) > 0)[0]
    for j in np.nonzero((W[verts] > 0).any(0))[0] if len(verts) else []:
        ancestors(int(j), include_self=True)
    return moves


def needed_joints(body) -> np.ndarray:
    """Sorted joint indices the regressor depends on: keypoint joints, joints skinning a keypoint
    vertex, and all their ancestors (the rest, e.g. MAMMAL's digits and tongue, never moves a keypoint)."""
    par = body.parents.cpu().numpy()
    kj = body.kp_joint.detach().cpu().numpy()
    kv = body.kp_vert.detach().cpu().numpy()
    W = body.skin_weights.detach().cpu().numpy()
    need = set(np.nonzero(kj.sum(0) > 0)[0].tolist())
    verts = np.nonzero(kv.sum(0) > 0)[0]
    if len(verts):
        need |= set(np.nonzero((W[verts] > 0).any(0))[0].tolist())
    for j in list(need):
        while par[j] >= 0:
            j = int(par[j])
            need.add(j)
    return np.array(sorted(need), dtype=np.int64)


class KeypointModel:
    """Differentiable (δ, B, R, t, log s) -> world keypoints (B,K,3) and joints (B,J',3), float64,
    from an :class:`~moremouse.body.articulated.ArticulatedBody`'s buffers. Only the vertices the
    regressor reads are skinned; with ``all_joints=False`` forward kinematics also runs on the J'
    :func:`needed_joints` only (MAMMAL: 55 of 140 joints, half the time), which gives the same
    keypoints but leaves the other joints (e.g. MAMMAL's toe tips) out of the returned joints."""

    def __init__(self, body, dtype=torch.float64, all_joints: bool = True):
        if not all(hasattr(body, a) for a in ("kp_vert", "kp_joint", "rest_offsets", "G_rest_inv", "bone_scales")):
            raise ValueError(f"keypoint fit needs an ArticulatedBody with a keypoint regressor, "
                             f"got {type(body).__name__}")
        if body.kp_joint.shape[0] == 0 or float(body.kp_vert.abs().sum() + body.kp_joint.abs().sum()) == 0:
            raise ValueError(f"{type(body).__name__} has no keypoint regressor")
        dev = body.rest_vertices.device
        cast = lambda x: x.detach().to(device=dev, dtype=dtype)  # noqa: E731
        self.body, self.dtype, self.dev = body, dtype, dev
        J = body.num_joints
        self.parents = body.parents  # full tree (roots, θ conversion)
        self.rest_rot, self.rest_offsets = cast(body.rest_rot), cast(body.rest_offsets)
        G_rest = torch.linalg.inv(cast(body.G_rest_inv))
        par = body.parents
        eye = torch.eye(3, dtype=dtype, device=dev).expand(J, 3, 3)
        self.P = torch.where((par >= 0)[:, None, None], G_rest[par.clamp_min(0), :3, :3], eye)
        # the sub-tree the keypoints depend on (joint order kept, so parents stay below children)
        keep = np.arange(J) if all_joints else needed_joints(body)
        remap = np.full(J, -1, dtype=np.int64)
        remap[keep] = np.arange(len(keep))
        par_np = par.cpu().numpy()[keep]
        self.keep = torch.as_tensor(keep, device=dev)
        self._par = torch.as_tensor(np.where(par_np >= 0, remap[np.maximum(par_np, 0)], -1), device=dev)
        self._levels = tree_levels(self._par)
        self._P, self._rest_rot = self.P[self.keep], self.rest_rot[self.keep]
        self._G_rest_inv, self._offsets = cast(body.G_rest_inv)[self.keep], self.rest_offsets[self.keep]
        kv = cast(body.kp_vert)
        self.vsub = torch.nonzero(kv.abs().sum(0) > 0).flatten()
        self._kp_vert = kv[:, self.vsub]
        self._rest_v = cast(body.rest_vertices)[self.vsub]
        self._W = cast(body.skin_weights)[self.vsub][:, self.keep]
        self._kp_joint = cast(body.kp_joint)[:, self.keep]
        self.nb = int(body.num_bone_params)

    def local_rotations(self, delta: Tensor) -> Tensor:
        """(B,J,3) canonical deltas of all joints -> (B,J,3,3) local rotations Pᵀ·exp(δ)·P·R_rest."""
        return self.P.transpose(-1, -2) @ axis_angle_to_matrix(delta) @ self.P @ self.rest_rot

    def forward(self, delta: Tensor, bones: Tensor, R: Tensor, t: Tensor, log_s: Tensor) -> Tuple[Tensor, Tensor]:
        """delta (B,J,3), bones (B,NB), R (B,3,3), t (B,3), log_s (B,1) -> keypoints (B,K,3), joints (B,J',3)
        of the needed joints, in the world frame."""
        d = delta[:, self.keep]
        lin = self._P.transpose(-1, -2) @ axis_angle_to_matrix(d) @ self._P @ self._rest_rot
        eye = torch.zeros(delta.shape[0], self.body.num_joints, 3, dtype=delta.dtype, device=delta.device)
        lin = lin @ self.body.local_linear(eye, bones)[:, self.keep]  # chest deformer, if any
        offsets = self._offsets[None] * self.body.bone_scales(bones)[:, self.keep, None]
        G = forward_kinematics(lin, offsets, self._par, self._levels)
        joints = G[..., :3, 3]
        kp = torch.einsum("kj,bjc->bkc", self._kp_joint, joints)
        if len(self.vsub):
            v = skin_vertices(G @ self._G_rest_inv, self._rest_v, self._W)
            kp = kp + torch.einsum("kv,bvc->bkc", self._kp_vert, v)
        s = torch.exp(log_s)[:, None]
        world = lambda x: s * torch.einsum("bij,bpj->bpi", R, x) + t[:, None]  # noqa: E731
        return world(kp), world(joints)


def _umeyama_batch(src: np.ndarray, dst: np.ndarray, vis: np.ndarray):
    """Per-frame similarity of src (K,3) onto dst (B,K,3) over the visible entries vis (B,K)."""
    from .fit_mesh import umeyama

    Rs, ts, ss = [], [], []
    for b in range(len(dst)):
        m = vis[b]
        R, t, s = umeyama(src[m], dst[b, m])
        Rs.append(R), ts.append(t), ss.append(s)
    return np.stack(Rs), np.stack(ts), np.array(ss)


def heading_only_global(model: KeypointModel, delta: Tensor, R: Tensor, t: Tensor, log_s: Tensor):
    """Re-split the orientation so that Ψ_g keeps only the heading (a rotation about world z).

    The body's tilt R_z(ψ)ᵀ·R goes into the root's delta (a rotation about the root joint o), and t
    absorbs the change of pivot: s·R_z·(E·(x − o) + o) + t' = s·R·x + t for E = R_z(ψ)ᵀ·R (root delta
    0 on entry). ψ follows the body's forward axis (−y), blended with its back (−(+z)) so that a
    mouse rearing to vertical keeps a defined heading. Returns (delta, R_z, t') with the same posed
    points (exactly, up to rounding)."""
    fwd = R @ torch.tensor([0.0, -1.0, 0.0], dtype=R.dtype, device=R.device)
    up = R @ torch.tensor([0.0, 0.0, 1.0], dtype=R.dtype, device=R.device)
    h = fwd - up
    psi = torch.atan2(h[:, 0], -h[:, 1])
    zero = torch.zeros_like(psi)
    Rz = axis_angle_to_matrix(torch.stack([zero, zero, psi], -1))
    E = Rz.transpose(-1, -2) @ R  # world tilt; root P = I, so exp(δ_root) = E
    roots = torch.nonzero(model.parents < 0).flatten()
    if len(roots) != 1:
        raise ValueError("heading_only_global needs a body with one root joint")
    r = int(roots[0])
    delta = delta.clone()
    delta[:, r] = matrix_to_axis_angle(E.double()).to(dtype=delta.dtype, device=delta.device)
    o = model.rest_offsets[r]  # the root's rest position (its offset from the origin)
    s = torch.exp(log_s)
    t_new = t + s * ((R - Rz) @ o)
    return delta, Rz, t_new


class _Problem:
    """The batched parameters (float64 leaves) and the staged objective."""

    def __init__(self, model: KeypointModel, target: Tensor, vis: Tensor, opts: KeypointFitOptions):
        from .fit_mesh import trunk_joints
        from .pose_behaviours import joint_limits

        body, J, B = model.body, model.body.num_joints, target.shape[0]
        if opts.floor_weight > 0 and len(model.keep) != J:
            raise ValueError("the floor term needs a KeypointModel with all_joints=True")
        self.model, self.target, self.vis, self.opts = model, target, vis, opts
        dt, dev = model.dtype, model.dev
        groups = body.joint_groups() if hasattr(body, "joint_groups") else {}
        self.lim = torch.as_tensor(joint_limits(groups, J) * float(opts.limit_scale), dtype=dt, device=dev)
        moves = torch.as_tensor(keypoint_joints(body), device=dev)
        roots = model.parents < 0
        self.free = moves & ~roots  # root delta: carried by r during the fit
        trunk = torch.zeros(J, dtype=torch.bool, device=dev)
        trunk[trunk_joints(body)] = True
        self.trunk = trunk & self.free
        # (0) closed-form start: rest keypoints -> labels, per frame
        with torch.no_grad():
            zeros = torch.zeros(1, J, 3, dtype=dt, device=dev)
            z = lambda *shape: torch.zeros(*shape, dtype=dt, device=dev)  # noqa: E731
            rest_kp, _ = model.forward(zeros, z(1, model.nb), torch.eye(3, dtype=dt, device=dev)[None], z(1, 3),
                                       z(1, 1))
        tgt = target.cpu().numpy()
        R0, t0, s0 = _umeyama_batch(rest_kp[0].cpu().numpy(), np.nan_to_num(tgt), vis.cpu().numpy())
        s_all = np.full(B, np.median(s0)) if opts.shared_shape else s0
        # keep each frame's rotation, re-solve t with the shared scale: t = mean(y) − s·R·mean(x)
        m = vis.cpu().numpy()
        for b in range(B):
            x, y = rest_kp[0].cpu().numpy()[m[b]], tgt[b, m[b]]
            t0[b] = y.mean(0) - s_all[b] * R0[b] @ x.mean(0)
        as_t = lambda a: torch.as_tensor(np.asarray(a), dtype=dt, device=dev)  # noqa: E731
        self.R0, self.t = as_t(R0), as_t(t0)
        self.omega = torch.zeros(B, 3, dtype=dt, device=dev)
        nshape = 1 if opts.shared_shape else B
        self.log_s = as_t(np.log(s_all[:nshape]))[:, None].clone()
        self.bones = torch.zeros(nshape, model.nb, dtype=dt, device=dev)
        self.delta = torch.zeros(B, J, 3, dtype=dt, device=dev)
        self.mu = self.inv_var = None  # the learnt pose prior of the last stage
        self.procrustes = self.residuals().detach()

    def expand(self, x: Tensor) -> Tensor:
        return x.expand(self.target.shape[0], -1) if x.shape[0] == 1 else x

    def rotation(self) -> Tensor:
        return axis_angle_to_matrix(self.omega) @ self.R0

    def posed(self, delta: Optional[Tensor] = None, bones: Optional[Tensor] = None):
        d = self.delta if delta is None else delta
        b = self.bones if bones is None else bones
        return self.model.forward(d, self.expand(b), self.rotation(), self.t, self.expand(self.log_s))

    def residuals(self) -> Tensor:
        """(B,K) keypoint distances (mm), NaN where the label is missing."""
        kp, _ = self.posed()
        d = (kp - torch.nan_to_num(self.target)).norm(dim=-1)
        return torch.where(self.vis, d, torch.full_like(d, float("nan")))

    def violation(self, delta: Tensor) -> Tensor:
        return torch.relu(delta - self.lim[..., 1]) + torch.relu(self.lim[..., 0] - delta)

    def objective(self, mask: Tensor, with_bones: bool, sigma: float) -> Tensor:
        """Mean over frames of the per-frame objective (see the module docstring)."""
        o = self.opts
        d = torch.where(mask[None, :, None], self.delta, self.delta.detach())
        b = self.bones if with_bones else self.bones.detach()
        kp, joints = self.posed(d, b)
        sq = ((kp - torch.nan_to_num(self.target)) ** 2).sum(-1)
        data = (sigma ** 2 * torch.log1p(sq / sigma ** 2) * self.vis).sum(-1)
        if self.mu is None:
            pose = o.pose_weight * (d ** 2).sum((-1, -2))
        else:  # learnt prior (last stage): diagonal Gaussian of the deltas over the frames
            pose = o.data_prior_weight * (((d - self.mu) ** 2) * self.inv_var).sum((-1, -2))
        pose = pose + o.limit_weight * (self.violation(d) ** 2).sum((-1, -2))
        floor = o.floor_weight * (torch.relu(o.floor_z - joints[..., 2]) ** 2).sum(-1) if o.floor_weight else 0.0
        bone = o.bone_weight * (b ** 2).sum() / b.shape[0] if self.model.nb else 0.0
        return (data + pose + floor).mean() + bone

    def run(self, progress=None) -> List[Dict]:
        J = self.model.body.num_joints
        none = torch.zeros(J, dtype=torch.bool, device=self.model.dev)
        with_b = self.model.nb > 0
        glob = [self.omega, self.t, self.log_s]
        plan = [("global", none, False, glob),
                ("trunk", self.trunk, False, glob + [self.delta]),
                ("all", self.free, with_b, glob + [self.delta] + ([self.bones] if with_b else []))]
        o = self.opts
        steps = list(zip(plan, o.iterations, o.robust_mm))
        if o.data_prior_weight > 0 and self.target.shape[0] >= 8:
            steps.append((("data_prior",) + plan[-1][1:], o.data_prior_iterations, o.robust_mm[-1]))
        stages = []
        for (name, mask, bones, params), n_iter, sigma in steps:
            if name == "data_prior":
                with torch.no_grad():
                    free = self.free[None, :, None]
                    self.mu = torch.where(free, self.delta.mean(0, keepdim=True), torch.zeros_like(self.delta[:1]))
                    var = self.delta.var(0, keepdim=True).clamp_min(o.data_prior_min_rad ** 2)
                    self.inv_var = 1.0 / var
            t0 = time.perf_counter()
            for p in params:
                p.requires_grad_(True)
            its, evals = run_lbfgs(params, lambda: self.objective(mask, bones, sigma), n_iter, self.opts.history,
                                   tolerance_grad=1e-9, tolerance_change=1e-12)
            for p in params:
                p.requires_grad_(False)
            with torch.no_grad():
                loss = float(self.objective(mask, bones, sigma))
                res = self.residuals()
            stages.append({"name": name, "iterations": its, "evaluations": evals, "objective": loss,
                           "robust_mm": sigma, "median_mm": float(np.nanmedian(res.cpu().numpy())),
                           "seconds": round(time.perf_counter() - t0, 3)})
            if progress is not None:
                progress(f"stage {name}: {its} iterations, median keypoint residual "
                         f"{stages[-1]['median_mm']:.2f} mm ({stages[-1]['seconds']:.1f} s)")
        return stages


def residual_table(residuals: np.ndarray, names) -> Dict:
    """(B,K) distances (NaN = missing) -> {per_keypoint: {name: {median, p90, n}}, overall: {...}}."""
    out = {}
    for k, n in enumerate(names):
        r = residuals[:, k]
        r = r[np.isfinite(r)]
        out[str(n)] = {"median": float(np.median(r)) if len(r) else float("nan"),
                       "p90": float(np.percentile(r, 90)) if len(r) else float("nan"), "n": int(len(r))}
    a = residuals[np.isfinite(residuals)]
    overall = {"median": float(np.median(a)), "p90": float(np.percentile(a, 90)), "mean": float(a.mean()),
               "max": float(a.max()), "n": int(len(a))}
    return {"per_keypoint": out, "overall": overall}


def _theta_from_delta(model: KeypointModel, delta: Tensor) -> np.ndarray:
    """(B,J,3) canonical deltas -> θ (rotation vectors of the local rotations), the spelling nearest rest θ."""
    return theta_nearest_rest(model.local_rotations(delta), model.body.rest_theta).numpy()


def fit_body_to_keypoints(body, keypoints, *, options=None, progress=None) -> Tuple[PoseParams, Dict]:
    """Fit Ψ of ``body`` to labelled 3D keypoints of B frames.

    Args:
        body: an :class:`~moremouse.body.articulated.ArticulatedBody` with a K-keypoint regressor.
        keypoints: (B,K,3) target keypoints (mm, the body's keypoint order), NaN = missing.
        options: :class:`KeypointFitOptions` or a dict of its fields.
        progress: optional callable receiving one line per stage.
    Returns:
        (PoseParams of batch B in the body's dtype: Ψ_g with heading-only r; report dict with the
        per-keypoint residuals (mm, the body's own forward pass on the returned Ψ), the Procrustes
        start, the stages, seconds and the options).
    """
    opts = options if isinstance(options, KeypointFitOptions) else KeypointFitOptions.from_dict(options)
    t_start = time.perf_counter()
    model = KeypointModel(body, all_joints=opts.floor_weight > 0)  # the floor term holds every joint up
    y = np.asarray(keypoints, np.float64)
    K = body.kp_joint.shape[0]
    if y.ndim != 3 or y.shape[1:] != (K, 3):
        raise InputError(f"keypoints must be (B,{K},3) in the body's keypoint order, got {y.shape}")
    vis = np.isfinite(y).all(-1)
    few = np.nonzero(vis.sum(1) < 4)[0]
    if len(few):
        raise InputError(f"frames {few.tolist()} have fewer than 4 labelled keypoints: cannot place the body")
    target = torch.as_tensor(y, dtype=model.dtype, device=model.dev)
    prob = _Problem(model, target, torch.as_tensor(vis, device=model.dev), opts)
    stages = prob.run(progress)
    with torch.no_grad():
        R = prob.rotation()
        delta, Rz, t = heading_only_global(model, prob.delta, R, prob.t, prob.expand(prob.log_s))
        theta = _theta_from_delta(model, delta)
        dtype = body.rest_vertices.dtype
        as_t = lambda a: torch.as_tensor(np.asarray(a), dtype=dtype)  # noqa: E731
        params = PoseParams(theta=as_t(theta), bone_lengths=as_t(prob.expand(prob.bones).cpu().numpy()),
                            rotation=as_t(matrix_to_axis_angle(Rz.double().cpu())), translation=as_t(t.cpu().numpy()),
                            scale=as_t(torch.exp(prob.expand(prob.log_s)).cpu().numpy()))
        out = body(params.to(device=body.rest_vertices.device))
        kp = out.keypoints.double().cpu().numpy()
        joints_z = out.joints[..., 2].double().cpu().numpy()
    res = np.where(vis, np.linalg.norm(kp - np.nan_to_num(y), axis=-1), np.nan)
    names = list(getattr(body, "keypoint_names", range(K)))
    viol = prob.violation(prob.delta).amax(-1)
    report = {
        "frames": int(len(y)), "missing_keypoints": int((~vis).sum()),
        "residual_mm": residual_table(res, names),
        "procrustes_residual_mm": residual_table(prob.procrustes.cpu().numpy(), names)["overall"],
        "stages": stages, "seconds": round(time.perf_counter() - t_start, 3),
        "scale": [float(v) for v in torch.exp(prob.log_s).flatten()[:8]],
        "bone_scale_range": [float(x) for x in (lambda s: (s.min(), s.max()))(body.bone_scales(params.bone_lengths))],
        "lowest_joint_mm": float(joints_z.min()),
        "limit_violations": {"joint_frames": int((viol > 1e-6).sum()), "max_rad": float(viol.max())},
        "free_joints": int(prob.free.sum()), "options": opts.as_dict(),
    }
    return params, report


__all__ = ["KeypointFitOptions", "KeypointModel", "fit_body_to_keypoints", "heading_only_global", "keypoint_joints",
           "needed_joints", "residual_table"]
