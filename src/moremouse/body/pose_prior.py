"""Pose priors: ``synthetic`` (seeded behaviour sequences) and ``dannce`` (real labelled poses).

``synthetic`` stands in for the markerless_mouse_1 motion: a mouse walking, turning, rearing, crouching,
grooming and exploring inside a square open field (default 40 cm, floor z = 0, mm).
Works with any :class:`~moremouse.body.articulated.ArticulatedBody` through its
``joint_groups()``: per-joint deltas are expressed in the canonical frame and converted to each
model's θ (which may replace non-identity rest rotations, as for MAMMAL).

``dannce`` serves Ψ fitted to the 81 hand-labelled 3D frames of markerless_mouse_1
(:mod:`moremouse.body.dannce_poses`), laid out so that the dense-view data's time split (first third
train, last third eval) takes train poses from video frames 0–5999 and eval poses from 12000–17999,
as the paper splits that sequence.
"""

from __future__ import annotations

import sys
from typing import Optional, Tuple

import numpy as np
import torch

from ..errors import ConfigError
from ..geometry.rotations import axis_angle_to_matrix, matrix_to_axis_angle, nearest_axis_angle
from ..registry import register
from .base import PoseParams, apply_global
from .pose_behaviours import BEHAVIOURS, behaviour_deltas, behaviour_weights, body_pitch, joint_limits, smooth_noise

SPLITS = ("train", "val", "test")


def time_split(num_frames: int, split: str) -> range:
    """Frame indices of a split: first third train, middle third val, last third test
    (the paper trains on the first 6000 and tests on the last 6000 of 18000 frames)."""
    if split not in SPLITS:
        raise ValueError(f"split must be one of {SPLITS}, got {split!r}")
    a, b = num_frames // 3, num_frames - num_frames // 3
    return {"train": range(0, a), "val": range(a, b), "test": range(b, num_frames)}[split]


@register("pose_prior", "synthetic")
class SyntheticPosePrior:
    """Args:
        body: the body model whose θ layout and joint groups are used.
        seed: random seed (same seed → identical sequence).
        fps: frames per second.
        arena_mm: side of the square arena centred at the origin.
    """

    def __init__(self, body, seed: int = 0, fps: float = 100.0, arena_mm: float = 400.0):
        if fps <= 0 or arena_mm <= 100:
            raise ConfigError(f"pose prior needs fps > 0 and arena_mm > 100, got fps={fps}, arena_mm={arena_mm}")
        if not all(hasattr(body, a) for a in ("joint_groups", "world_transforms", "G_rest_inv", "rest_rot")):
            raise ValueError(f"pose prior needs an ArticulatedBody (joint_groups, world_transforms, rest frames); "
                             f"got {type(body).__name__}")
        self.body, self.seed, self.fps, self.arena_mm = body, int(seed), float(fps), float(arena_mm)
        self.groups = body.joint_groups()
        J = body.num_joints
        self.limits = joint_limits(self.groups, J)  # (J,3,2)
        rest_rot = body.rest_rot.detach().cpu().double().numpy()
        G_rest_rot = np.linalg.inv(body.G_rest_inv.detach().cpu().double().numpy())[:, :3, :3]
        par = body.parents.cpu().numpy()
        self._P = np.where((par >= 0)[:, None, None], G_rest_rot[np.maximum(par, 0)], np.eye(3))
        self._rest_rot = rest_rot
        self._rest_theta = body.rest_theta.detach().cpu().double().numpy()
        hips = [g[0] for k, g in self.groups.items() if k in ("leg_hl", "leg_hr") and g]
        rj = body.rest_joints.detach().cpu().double().numpy()
        self._pivot = rj[hips].mean(0) if hips else rj[0]  # rearing pivots about the hips

    # -- the pieces ------------------------------------------------------------------------------
    def sample_controls(self, num_frames: int) -> dict:
        """Behaviour weights (T,NB), per-joint deltas (T,J,3), heading (T,), planar xy (T,2)."""
        rng = np.random.default_rng(self.seed)
        T, dt = int(num_frames), 1.0 / self.fps
        t = np.arange(T) * dt
        W = behaviour_weights(T, self.fps, rng)
        w = {b: W[:, i] for i, b in enumerate(BEHAVIOURS)}
        speed = (w["walk"] * (110 + 40 * smooth_noise(t, rng, 0.3)) + (w["turn_left"] + w["turn_right"]) * 45
                 + w["explore"] * (20 + 15 * smooth_noise(t, rng, 0.5)))
        turn = 1.6 * (w["turn_left"] - w["turn_right"]) + 0.35 * smooth_noise(t, rng, 0.2) * (w["walk"] + w["explore"])
        heading, xy = np.zeros(T), np.zeros((T, 2))
        h, p = rng.uniform(-np.pi, np.pi), rng.uniform(-0.1, 0.1, 2) * self.arena_mm
        half, margin, zone = self.arena_mm / 2, 80.0, 160.0  # keep the ~18 cm long mouse off the walls
        steer, s_f = np.zeros(T), 0.0
        alpha = dt / (0.3 + dt)  # low-pass the steering (τ = 0.3 s) so the heading rate stays smooth
        for i in range(T):  # integrate the trajectory; steer back towards the centre near walls
            fwd = np.array([np.sin(h), -np.cos(h)])
            wall = half - np.abs(p).max()
            gain = float(np.clip((zone - wall) / (zone - margin), 0.0, 1.0))
            to_c = -p / max(np.linalg.norm(p), 1e-6)
            cross = fwd[0] * to_c[1] - fwd[1] * to_c[0]  # sin of the angle from heading to the centre
            s_f += alpha * (3.0 * gain * (cross if fwd @ to_c > -0.95 else 1.0) - s_f)
            steer[i] = s_f
            h += (turn[i] + steer[i]) * dt
            p = np.clip(p + fwd * speed[i] * dt, -half + margin, half - margin)
            heading[i], xy[i] = h, p
        pitch = body_pitch(W, t, rng)
        gait = 2 * np.pi * np.cumsum((2.0 + 2.5 * np.clip(speed / 150, 0, 1.2)) * dt)
        D = behaviour_deltas(self.groups, self.body.num_joints, W, t, speed, np.clip(turn + 0.3 * steer, -2, 2),
                             gait, pitch, rng)
        D = np.clip(D, self.limits[None, ..., 0], self.limits[None, ..., 1])
        return dict(weights=W, deltas=D, heading=heading, xy=xy, speed=speed, pitch=pitch)

    def deltas_to_theta(self, D: np.ndarray) -> np.ndarray:
        """(T,J,3) canonical deltas -> (T,J,3) model θ: R_local = Pᵀ·exp(δ)·P·R_rest, P = parent rest frame.

        Rotation vectors near π have two spellings: θ is the one nearest the rest θ (continuity)."""
        Dm = axis_angle_to_matrix(torch.as_tensor(np.asarray(D), dtype=torch.float64))
        P = torch.as_tensor(self._P, dtype=torch.float64)
        Rl = P.transpose(-1, -2) @ Dm @ (P @ torch.as_tensor(self._rest_rot, dtype=torch.float64))
        rest = torch.as_tensor(self._rest_theta, dtype=torch.float64)
        return nearest_axis_angle(matrix_to_axis_angle(Rl), rest).numpy()

    def sample_sequence(self, num_frames: int) -> PoseParams:
        """T frames of Ψ (float32): θ (T,J,3), bones zero, yaw-only r, t inside the arena, s = 1."""
        c = self.sample_controls(num_frames)
        T = int(num_frames)
        ref = self.body.rest_vertices
        theta = torch.as_tensor(self.deltas_to_theta(c["deltas"]), dtype=ref.dtype)
        # Ψ_g: R = R_z(heading) · R_x(-pitch); the pitch pivots about the hip point h
        zero = np.zeros(T)
        Rp = axis_angle_to_matrix(torch.as_tensor(np.stack([-c["pitch"], zero, zero], 1), dtype=torch.float64))
        Ry = axis_angle_to_matrix(torch.as_tensor(np.stack([zero, zero, c["heading"]], 1), dtype=torch.float64))
        Rg = Ry @ Rp
        pivot = torch.as_tensor(self._pivot, dtype=torch.float64)
        trans = np.zeros((T, 3))
        trans[:, :2] = c["xy"]
        trans += (Ry @ (pivot - Rp @ pivot)[..., None])[..., 0].numpy()
        params = PoseParams(theta=theta, bone_lengths=torch.zeros(T, self.body.num_bone_params, dtype=ref.dtype),
                            rotation=matrix_to_axis_angle(Rg).to(ref.dtype),
                            translation=torch.as_tensor(trans, dtype=ref.dtype), scale=torch.ones(T, 1, dtype=ref.dtype))
        # floor contact: lift each frame so its lowest joint sits as high as the rest pose's lowest
        with torch.no_grad():
            z = []
            for i in range(0, T, 4096):
                chunk = params[i:i + 4096].to(ref.device)
                J = self.body.world_transforms(chunk)[..., :3, 3]
                z.append(apply_global(J, chunk)[..., 2].min(1).values.cpu())
            z = torch.cat(z)
        params.translation[:, 2] += float(self.body.rest_joints[:, 2].min()) - z
        return params


def spread_index(num_positions: int, num_items: int) -> np.ndarray:
    """(num_positions,) indices into ``num_items`` items, evenly spread and in order: position p gets
    item round(p·(n−1)/(L−1)). L ≥ n repeats items in runs; an even subset of the L positions of n
    entries (``data.plan.even_subset``) then meets every item exactly once. L < n picks items evenly."""
    L, n = int(num_positions), int(num_items)
    if n < 1:
        raise ValueError("spread_index needs at least one item")
    if L <= 1:
        return np.zeros(max(L, 0), dtype=np.int64)
    return np.rint(np.arange(L) * (n - 1) / (L - 1)).astype(np.int64)


@register("pose_prior", "dannce")
class DannceFitPosePrior:
    """Real poses: Ψ of ``body`` fitted to the 81 labelled 3D frames of DANNCE markerless_mouse_1.

    The fit (:func:`moremouse.body.dannce_poses.dannce_poses`: 22 keypoints through the body's own
    regressor, robust, pose prior, shared shape) is read from the user cache, or made on first use
    (30-90 s, one progress line per stage on stderr). Needs the real asset
    ``real/markerless_mouse_1/labels.npz`` (one-line error naming it when absent).

    :meth:`sample_sequence` (T) fills the positions of :func:`time_split` (T, split) with the
    labelled frames of the same split by *video* frame (:data:`~moremouse.body.dannce_poses.SPLIT_FRAMES`:
    train 0–5999, 40 frames; val 6000–11999, 26; test 12000–17999, 15), in frame order, evenly
    spread (:func:`spread_index`). The dense-view data takes its train frames from the first third
    and its eval frames from the last, so with ``data.generation.train.max_frames=40`` and
    ``eval.max_frames=15`` every labelled frame of the split is used once; larger values repeat frames.

    Args:
        body: the body model whose Ψ is fitted (its θ layout).
        fit: options of :class:`~moremouse.body.fit_keypoints.KeypointFitOptions` (part of the cache key).
        assets: folder holding ``real/`` (null: the shared-assets lookup, ``$MOREMOUSE_ASSETS``).
        version: the fit version the config was written for
            (:data:`~moremouse.body.dannce_poses.FIT_VERSION`); it is in the config so that the
            dense-view dataset's folder hash changes with the fit. Another value is refused.
    """

    def __init__(self, body, fit: Optional[dict] = None, assets: Optional[str] = None, version: Optional[int] = None):
        from .dannce_poses import FIT_VERSION, dannce_poses
        from .fit_keypoints import KeypointFitOptions

        if version is not None and version != FIT_VERSION:
            raise ConfigError(f"pose_prior.version={version} but this code fits DANNCE poses with version "
                              f"{FIT_VERSION}: set pose_prior.version={FIT_VERSION} (a dataset made with the old "
                              f"fit keeps its own folder)")
        KeypointFitOptions.from_dict(fit)  # refuse bad options before any work
        self.body = body
        self.params, self.frame_index, self.report = dannce_poses(
            body, dict(fit) if fit else None, assets_root=assets,
            progress=lambda line: print(f"pose_prior dannce: {line}", file=sys.stderr, flush=True))
        dtype = body.rest_vertices.dtype
        self.params = self.params.to(dtype=dtype)

    def split(self, split: str) -> Tuple[PoseParams, np.ndarray]:
        """(PoseParams, video frame indices) of the labelled frames of ``split`` (train / val / test)."""
        from .dannce_poses import split_mask

        idx = np.nonzero(split_mask(self.frame_index, split))[0]
        return self.params[torch.as_tensor(idx)], self.frame_index[idx]

    def sequence_frames(self, num_frames: int) -> np.ndarray:
        """(T,) index into the labelled frames of each position of :meth:`sample_sequence` (T)."""
        from .dannce_poses import split_mask

        T = int(num_frames)
        if T < 1:
            raise ConfigError(f"pose prior dannce: num_frames must be >= 1, got {num_frames}")
        out = np.zeros(T, dtype=np.int64)
        for s in SPLITS:
            pos = np.asarray(time_split(T, s))
            if not len(pos):
                continue
            items = np.nonzero(split_mask(self.frame_index, s))[0]
            if not len(items):
                raise ConfigError(f"pose prior dannce: no labelled frame in the {s} range")
            out[pos] = items[spread_index(len(pos), len(items))]
        return out

    def sample_sequence(self, num_frames: int) -> PoseParams:
        """T frames of the fitted Ψ (float): θ (T,J,3), B (T,NB), heading-only r, t and s in the
        DANNCE world (mm, floor z = 0)."""
        return self.params[torch.as_tensor(self.sequence_frames(num_frames))]


__all__ = ["DannceFitPosePrior", "SyntheticPosePrior", "spread_index", "time_split", "SPLITS"]
