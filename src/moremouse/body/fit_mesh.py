"""Fit a body model's Ψ = {θ, B, r, t, s} to a mesh of the same topology (issue #13 §2; ours).

Real captures come with fitted *meshes* (the MAMMAL frame-0 fits are OBJs in DANNCE world mm), not
with Ψ. :func:`fit_body_to_mesh` recovers Ψ by minimising the mean squared vertex distance (mm²)
to the target plus a pose prior, a soft joint-limit term and a bone-length prior. The paper takes
Ψ from MAMMAL's own fitter and describes no mesh fit, so everything here is our choice:

* local rotations are parameterised as canonical-frame deltas δ_j (the pose prior's convention,
  :meth:`SyntheticPosePrior.deltas_to_theta`): R_local,j = P_jᵀ · exp(δ_j) · P_j · R_rest,j with
  P_j the rest world rotation of j's parent, so δ = 0 is the rest pose and the prior's joint limits
  (:func:`~moremouse.body.pose_behaviours.joint_limits`, (pitch, roll, yaw) per joint) apply as is;
* stages: (0) closed-form similarity (Umeyama) of the rest mesh to the target, weighted by the
  trunk joints' skinning weight; (1) r, t, s by L-BFGS; (2) r, t, s + the trunk joints (root,
  spine, pelvis, neck, head and their ancestors) on a vertex subset; (3) everything (all δ, and B
  when ``fit_bones``) on every vertex. L-BFGS with strong-Wolfe line search, float64, no random
  numbers: the same input gives the same Ψ.

Units: body models work in mm; the target is multiplied by ``mm_per_unit`` first (1 for DANNCE
world mm, 180 for dense-view scene units). Residuals are reported in mm, measured with the body
model's own forward pass on the returned (float32) Ψ.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, fields
from typing import Dict, List, Optional, Tuple

import numpy as np
import torch
from torch import Tensor

from ..errors import ConfigError, InputError
from ..geometry.rotations import axis_angle_to_matrix, matrix_to_axis_angle, nearest_axis_angle
from .base import PoseParams
from .lbs import forward_kinematics, skin_vertices, tree_levels

TRUNK_GROUPS = ("root", "spine", "pelvis", "neck", "head")


@dataclass
class MeshFitOptions:
    """Fit settings (all ours; the paper has no mesh fit).

    Attributes:
        iterations: L-BFGS iterations of the stages (global, trunk, all).
        pose_weight: weight of mean_j |δ_j|² (rad²) against the mean squared vertex error (mm²).
        limit_weight: weight of the mean squared joint-limit violation (rad²).
        bone_weight: weight of mean_g b_g² (bone-length parameters, 0 = rest lengths).
        fit_bones: also fit B (else B stays at ``init``'s or 0).
        subsample: vertices used by stages 1-2 (every k-th; the last stage uses all).
        history: L-BFGS history size.
    """

    iterations: Tuple[int, int, int] = (30, 60, 1000)
    pose_weight: float = 1e-2
    limit_weight: float = 1.0
    bone_weight: float = 1e-2
    fit_bones: bool = True
    subsample: int = 2000
    history: int = 50

    @staticmethod
    def from_dict(d: Optional[dict]) -> "MeshFitOptions":
        d = dict(d or {})
        known = [f.name for f in fields(MeshFitOptions)]
        unknown = sorted(set(d) - set(known))
        if unknown:
            raise ConfigError(f"fit: unknown option{'s' if len(unknown) > 1 else ''} {', '.join(unknown)}; "
                              f"known: {', '.join(known)}")
        opts = MeshFitOptions(**d)
        its = tuple(int(i) for i in opts.iterations)
        if len(its) != 3 or min(its) < 0:
            raise ConfigError(f"fit.iterations must be three integers >= 0 (global, trunk, all), got {opts.iterations}")
        for k in ("pose_weight", "limit_weight", "bone_weight"):
            if not float(getattr(opts, k)) >= 0:
                raise ConfigError(f"fit.{k} must be a number >= 0, got {getattr(opts, k)!r}")
        if int(opts.subsample) < 1 or int(opts.history) < 1:
            raise ConfigError(f"fit.subsample and fit.history must be >= 1, got {opts.subsample}, {opts.history}")
        opts.iterations = its
        return opts


def umeyama(src: np.ndarray, dst: np.ndarray,
            weights: Optional[np.ndarray] = None) -> Tuple[np.ndarray, np.ndarray, float]:
    """Closed-form similarity (Umeyama 1991) minimising Σ w |s·R·src + t − dst|².

    Args:
        src, dst: (N,3) corresponding points. weights: (N,) >= 0 (default 1).
    Returns:
        R (3,3) proper rotation, t (3,), s > 0.
    """
    src, dst = np.asarray(src, np.float64), np.asarray(dst, np.float64)
    w = np.ones(len(src)) if weights is None else np.asarray(weights, np.float64)
    w = w / w.sum()
    mu_s, mu_d = w @ src, w @ dst
    xs, xd = src - mu_s, dst - mu_d
    cov = (xd * w[:, None]).T @ xs
    U, S, Vt = np.linalg.svd(cov)
    D = np.eye(3)
    D[2, 2] = np.sign(np.linalg.det(U) * np.linalg.det(Vt)) or 1.0
    R = U @ D @ Vt
    var = float(w @ (xs ** 2).sum(1))
    s = float(np.trace(np.diag(S) @ D) / max(var, 1e-12))
    return R, mu_d - s * R @ mu_s, s


def target_for_body(body, vertices: np.ndarray, faces: Optional[np.ndarray] = None, what: str = "mesh") -> np.ndarray:
    """The target's vertices in the body's vertex order: (V,3) float64.

    A target with the body's vertex count is used as is; one with the full MAMMAL count is reduced
    by the body's ``dropped_vertices`` (mouth interior). ``faces`` (F,3), when given, must be the
    body's faces (after that reduction): same topology, same vertex order.
    """
    v = np.asarray(vertices, np.float64)
    if v.ndim != 2 or v.shape[1] != 3:
        raise InputError(f"{what}: vertices must be (V,3), got {v.shape}")
    if not np.isfinite(v).all():
        raise InputError(f"{what}: vertices contain NaN or inf")
    body_faces = body.faces.cpu().numpy()
    dropped = getattr(body, "dropped_vertices", None)
    if len(v) == body.num_vertices:
        keep, mapped = None, None if faces is None else np.asarray(faces, np.int64)
    elif dropped is not None and dropped.any() and len(v) == len(dropped):
        keep = ~dropped
        mapped = None
        if faces is not None:
            f = np.asarray(faces, np.int64)
            new_id = np.cumsum(keep) - 1
            mapped = new_id[f[~dropped[f].any(1)]]
    else:
        full = f" (or {len(dropped)} with the mouth interior)" if dropped is not None and dropped.any() else ""
        raise InputError(f"{what}: {len(v)} vertices, the body model has {body.num_vertices}{full}: "
                         "not the body's topology")
    if mapped is not None and (mapped.shape != body_faces.shape or not np.array_equal(mapped, body_faces)):
        raise InputError(f"{what}: same vertex count but different faces than the body model: not its topology "
                         "(the fit needs the model's own vertex order)")
    return v if keep is None else v[keep]


class _Fitter:
    """Differentiable Ψ(δ, b, ω, t, log s) -> vertices, in float64, from the body's buffers."""

    def __init__(self, body, dtype=torch.float64):
        dev = body.rest_vertices.device
        self.body, self.dtype, self.dev = body, dtype, dev
        cast = lambda x: x.detach().to(dtype)  # noqa: E731
        self.parents = body.parents
        self.levels = tree_levels(body.parents)
        self.rest_rot = cast(body.rest_rot)
        G_rest = torch.linalg.inv(cast(body.G_rest_inv))
        par = body.parents
        eye = torch.eye(3, dtype=dtype, device=dev).expand(body.num_joints, 3, 3)
        self.P = torch.where((par >= 0)[:, None, None], G_rest[par.clamp_min(0), :3, :3], eye)  # parent rest frames
        self.G_rest_inv = cast(body.G_rest_inv)
        self.rest_vertices, self.weights = cast(body.rest_vertices), cast(body.skin_weights)
        self.rest_offsets = cast(body.rest_offsets)
        self.nb = int(body.num_bone_params)

    def local_rotations(self, delta: Tensor) -> Tensor:
        """(J,3) canonical deltas -> (J,3,3) local rotations Pᵀ·exp(δ)·P·R_rest."""
        return self.P.transpose(-1, -2) @ axis_angle_to_matrix(delta) @ self.P @ self.rest_rot

    def vertices(self, delta: Tensor, bones: Tensor, R_glob: Tensor, t: Tensor, log_s: Tensor,
                 idx: Optional[Tensor] = None) -> Tensor:
        """(V',3) posed vertices (mm) of the subset ``idx`` (all when None)."""
        lin = self.local_rotations(delta)[None]
        b = bones[None]
        lin = lin @ self.body.local_linear(torch.zeros_like(lin[..., 0]), b)  # chest deformer, if any
        offsets = self.rest_offsets[None] * self.body.bone_scales(b)[..., None]
        G = forward_kinematics(lin, offsets, self.parents, self.levels)
        A = G @ self.G_rest_inv
        rv, W = (self.rest_vertices, self.weights) if idx is None else (self.rest_vertices[idx], self.weights[idx])
        v = skin_vertices(A, rv, W)[0]
        return torch.exp(log_s) * v @ R_glob.T + t


def trunk_joints(body) -> List[int]:
    """The root-to-head chain: joints of the trunk groups and all their ancestors."""
    groups = body.joint_groups() if hasattr(body, "joint_groups") else {}
    ids = {j for g in TRUNK_GROUPS for j in groups.get(g, [])}
    par = body.parents.tolist()
    if not ids:  # no named groups: the joints at depth <= 3
        depth = []
        for p in par:
            depth.append(0 if p < 0 else depth[p] + 1)
        ids = {j for j, d in enumerate(depth) if d <= 3}
    for j in list(ids):
        while par[j] >= 0:
            j = par[j]
            ids.add(j)
    return sorted(ids)


def _init_global(fitter: _Fitter, target: Tensor, trunk: List[int], init: Optional[PoseParams]):
    """(R0 (3,3), t (3,), log s (1,), δ (J,3), b (NB,)) starting values."""
    J = fitter.body.num_joints
    if init is None:
        w = fitter.weights[:, trunk].sum(1).clamp(0, 1).cpu().numpy() + 1e-3
        R0, t0, s0 = umeyama(fitter.rest_vertices.cpu().numpy(), target.cpu().numpy(), w)
        delta = torch.zeros(J, 3, dtype=fitter.dtype, device=fitter.dev)
        bones = torch.zeros(fitter.nb, dtype=fitter.dtype, device=fitter.dev)
        return (torch.as_tensor(R0, dtype=fitter.dtype, device=fitter.dev),
                torch.as_tensor(t0, dtype=fitter.dtype, device=fitter.dev),
                torch.tensor([math.log(s0)], dtype=fitter.dtype, device=fitter.dev), delta, bones)
    p = init[0].to(device=fitter.dev, dtype=fitter.dtype)
    R_loc = axis_angle_to_matrix(p.theta[0])
    E = fitter.P @ R_loc @ fitter.rest_rot.transpose(-1, -2) @ fitter.P.transpose(-1, -2)  # exp(δ)
    delta = matrix_to_axis_angle(E.double()).to(fitter.dtype)
    return (axis_angle_to_matrix(p.rotation[0]), p.translation[0].clone(), p.scale[0].log(), delta,
            p.bone_lengths[0].clone())


def run_lbfgs(params: List[Tensor], closure, max_iter: int, history: int, *, tolerance_grad: float = 1e-10,
              tolerance_change: float = 1e-14) -> Tuple[int, int]:
    """Minimise ``closure()`` over ``params`` with L-BFGS (strong-Wolfe line search) for up to
    ``max_iter`` iterations; (iterations, function evaluations), (0, 0) when there is nothing to do.
    Shared by the mesh fit and the keypoint fit (:mod:`~moremouse.body.fit_keypoints`)."""
    if max_iter <= 0 or not params:
        return 0, 0
    opt = torch.optim.LBFGS(params, lr=1.0, max_iter=max_iter, max_eval=int(max_iter * 1.5) + 10,
                            history_size=history, line_search_fn="strong_wolfe", tolerance_grad=tolerance_grad,
                            tolerance_change=tolerance_change)

    def step():
        opt.zero_grad()
        loss = closure()
        loss.backward()
        return loss

    opt.step(step)
    st = opt.state[opt.param_groups[0]["params"][0]]
    return int(st.get("n_iter", 0)), int(st.get("func_evals", 0))


def theta_nearest_rest(local_rotations: Tensor, rest_theta: Tensor) -> Tensor:
    """(...,J,3,3) local rotations -> (...,J,3) θ (float64, CPU): their rotation vectors, each in the
    spelling nearest the body's (J,3) rest θ (a rotation vector near π has two; as the pose prior does).
    Shared by the mesh fit and the keypoint fit."""
    theta = matrix_to_axis_angle(local_rotations.detach().double().cpu())
    return nearest_axis_angle(theta, rest_theta.detach().double().cpu())


class _Problem:
    """The parameters being fitted (float64 leaves) and the staged objective."""

    def __init__(self, fitter: _Fitter, target: Tensor, opts: MeshFitOptions, init: Optional[PoseParams]):
        from .pose_behaviours import joint_limits

        body, J = fitter.body, fitter.body.num_joints
        self.fitter, self.target, self.opts = fitter, target, opts
        self.trunk = trunk_joints(body)
        self.R0, self.t, self.log_s, self.delta, self.bones = _init_global(fitter, target, self.trunk, init)
        self.omega = torch.zeros(3, dtype=fitter.dtype, device=fitter.dev)
        groups = body.joint_groups() if hasattr(body, "joint_groups") else {}
        self.lim = torch.as_tensor(joint_limits(groups, J), dtype=fitter.dtype, device=fitter.dev)  # (J,3,2)
        V = len(target)
        self.sub = torch.arange(0, V, max(1, math.ceil(V / opts.subsample)), device=fitter.dev)

    def vertices(self, delta: Tensor, bones: Tensor, idx: Optional[Tensor] = None) -> Tensor:
        R = axis_angle_to_matrix(self.omega) @ self.R0
        return self.fitter.vertices(delta, bones, R, self.t, self.log_s, idx)

    def violation(self, delta: Tensor) -> Tensor:
        """(J,3) how far each δ component lies outside its joint limit (rad)."""
        return torch.relu(delta - self.lim[..., 1]) + torch.relu(self.lim[..., 0] - delta)

    def objective(self, mask: Optional[Tensor], idx: Optional[Tensor], with_bones: bool) -> Tensor:
        """Mean squared vertex error (mm²) + priors; joints outside ``mask`` and B (unless
        ``with_bones``) are held fixed; ``idx`` = the vertex subset (None: all)."""
        o = self.opts
        d = self.delta if mask is None else torch.where(mask[:, None], self.delta, self.delta.detach())
        b = self.bones if with_bones else self.bones.detach()
        tgt = self.target if idx is None else self.target[idx]
        data = ((self.vertices(d, b, idx) - tgt) ** 2).sum(-1).mean()
        bone = o.bone_weight * (b ** 2).mean() if self.fitter.nb else 0.0
        limits = (self.violation(d) ** 2).sum(-1).mean()
        return data + o.pose_weight * (d ** 2).sum(-1).mean() + o.limit_weight * limits + bone

    def run(self) -> List[Dict]:
        """Stages global (r, t, s), trunk (+ trunk joints), all (+ every joint, B); one report per stage."""
        J, dev = self.fitter.body.num_joints, self.fitter.dev
        trunk = torch.zeros(J, dtype=torch.bool, device=dev)
        trunk[self.trunk] = True
        with_b = self.opts.fit_bones and self.fitter.nb > 0
        glob = [self.omega, self.t, self.log_s]
        plan = [("global", torch.zeros_like(trunk), self.sub, False, glob),
                ("trunk", trunk, self.sub, False, glob + [self.delta]),
                ("all", None, None, with_b, glob + [self.delta] + ([self.bones] if with_b else []))]
        stages = []
        for (name, mask, idx, bones, params), n_iter in zip(plan, self.opts.iterations):
            t0 = time.perf_counter()
            for p in params:
                p.requires_grad_(True)
            its, evals = run_lbfgs(params, lambda: self.objective(mask, idx, bones), n_iter, self.opts.history)
            for p in params:
                p.requires_grad_(False)
            with torch.no_grad():
                loss = float(self.objective(mask, idx, bones))
            stages.append({"name": name, "iterations": its, "evaluations": evals, "objective": loss,
                           "vertices": int(len(self.target) if idx is None else len(idx)),
                           "seconds": round(time.perf_counter() - t0, 3)})
        return stages


def fit_body_to_mesh(body, vertices, faces=None, *, mm_per_unit: float = 1.0, init: Optional[PoseParams] = None,
                     options=None, what: str = "mesh") -> Tuple[PoseParams, Dict]:
    """Fit Ψ of ``body`` (an :class:`~moremouse.body.articulated.ArticulatedBody`) to a mesh.

    Args:
        body: the body model (its vertex order is the target's).
        vertices: (V,3) target vertices in units of ``1/mm_per_unit`` mm (V = body.num_vertices, or the
            full MAMMAL count for a body without the mouth interior).
        faces: optional (F,3) target faces, checked against the body's (same topology).
        mm_per_unit: mm per target unit (1: mm, e.g. DANNCE world; 180: dense-view scene units).
        init: optional PoseParams (batch 1) to start from instead of the Procrustes initialisation.
        options: :class:`MeshFitOptions` or a dict of its fields.
        what: names the target in error messages.
    Returns:
        (PoseParams of batch 1 in the body's dtype, giving the target in mm; report dict with the
        vertex residual in mm (mean / median / rms / p95 / max), iterations, evaluations, seconds).
    """
    opts = options if isinstance(options, MeshFitOptions) else MeshFitOptions.from_dict(options)
    if not mm_per_unit > 0:
        raise ConfigError(f"mm_per_unit must be > 0, got {mm_per_unit}")
    t_start = time.perf_counter()
    fitter = _Fitter(body)
    target_np = target_for_body(body, vertices, faces, what) * float(mm_per_unit)
    target = torch.as_tensor(target_np, dtype=fitter.dtype, device=fitter.dev)
    prob = _Problem(fitter, target, opts, init)
    with torch.no_grad():
        procrustes = _residuals(prob.vertices(prob.delta, prob.bones), target)
    stages = prob.run()
    with torch.no_grad():
        v_fit = prob.vertices(prob.delta, prob.bones)
        R_glob = axis_angle_to_matrix(prob.omega) @ prob.R0
        params = _to_pose_params(fitter, prob.delta, prob.bones, R_glob, prob.t, prob.log_s, body.rest_vertices.dtype)
        v_body = body(params.to(device=body.rest_vertices.device)).vertices[0].to(fitter.dtype)
        viol = prob.violation(prob.delta).amax(-1)
        scales = body.bone_scales(params.bone_lengths)
    report = {
        "vertices": int(len(target)), "mm_per_unit": float(mm_per_unit), "residual_mm": _residuals(v_body, target),
        "procrustes_residual_mm": procrustes, "stages": stages,
        "iterations": sum(s["iterations"] for s in stages), "evaluations": sum(s["evaluations"] for s in stages),
        "seconds": round(time.perf_counter() - t_start, 3),
        "float32_vs_float64_mm": float((v_body - v_fit).norm(dim=-1).max()),
        "scale": float(params.scale[0, 0]), "bone_scale_range": [float(scales.min()), float(scales.max())],
        "limit_violations": {"joints": int((viol > 1e-6).sum()), "max_rad": float(viol.max())},
        "trunk_joints": len(prob.trunk),
        "options": {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(opts).items()},
    }
    return params, report


def fit_body_to_meshes(body, meshes, faces=None, *, mm_per_unit: float = 1.0, warm_start: bool = True,
                       options=None, warm_options=None, names=None,
                       faces_list=None) -> Tuple[PoseParams, List[Dict]]:
    """Fit a sequence of meshes (e.g. consecutive frames): (PoseParams of batch T, T reports).

    Args:
        meshes: T arrays (V,3) as for :func:`fit_body_to_mesh`; faces: optional (F,3), shared, or
            ``faces_list``: T optional (F,3) arrays, one per mesh.
        warm_start: start frame i > 0 from frame i-1's Ψ (no Procrustes), with ``warm_options``
            (default ``options``): consecutive frames differ little, so fewer iterations do.
        names: T labels for error messages.
    """
    out, reports, prev = [], [], None
    for i, v in enumerate(meshes):
        init = prev if warm_start else None
        opts = warm_options if (init is not None and warm_options is not None) else options
        f = faces_list[i] if faces_list is not None else faces
        prev, rep = fit_body_to_mesh(body, v, f, mm_per_unit=mm_per_unit, init=init, options=opts,
                                     what=names[i] if names else f"mesh {i}")
        rep["warm_start"] = init is not None
        out.append(prev)
        reports.append(rep)
    if not out:
        raise InputError("no meshes to fit")
    return PoseParams.cat(out), reports


def _residuals(v: Tensor, target: Tensor) -> Dict[str, float]:
    d = (v - target).norm(dim=-1).double().cpu()
    return {"mean": float(d.mean()), "median": float(d.median()), "rms": float(d.pow(2).mean().sqrt()),
            "p95": float(d.quantile(0.95)), "max": float(d.max())}


def _to_pose_params(fitter: _Fitter, delta, bones, R_glob, t, log_s, dtype) -> PoseParams:
    """Canonical deltas and the global similarity -> PoseParams (θ = rotvec of the local rotations)."""
    theta = theta_nearest_rest(fitter.local_rotations(delta), fitter.body.rest_theta)
    as_t = lambda x: torch.as_tensor(np.asarray(x), dtype=dtype)[None]  # noqa: E731
    return PoseParams(theta=as_t(theta), bone_lengths=as_t(bones.cpu().numpy()),
                      rotation=as_t(matrix_to_axis_angle(R_glob.double().cpu())), translation=as_t(t.cpu().numpy()),
                      scale=as_t([math.exp(float(log_s))]))


__all__ = ["MeshFitOptions", "fit_body_to_mesh", "fit_body_to_meshes", "run_lbfgs", "target_for_body",
           "theta_nearest_rest", "trunk_joints", "umeyama"]
