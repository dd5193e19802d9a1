"""``synthetic`` pose prior: seeded, smooth, anatomically limited behaviour sequences.

Stands in for the markerless_mouse_1 motion: a mouse walking, turning, rearing, crouching,
grooming and exploring inside a square open field (default 40 cm, floor z = 0, mm).
Works with any :class:`~moremouse.body.articulated.ArticulatedBody` through its
``joint_groups()``: per-joint deltas are expressed in the canonical frame and converted to each
model's θ (which may replace non-identity rest rotations, as for MAMMAL).
"""

from __future__ import annotations

import numpy as np
import torch

from ..errors import ConfigError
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
        """(T,J,3) canonical deltas -> (T,J,3) model θ: R_local = Pᵀ·exp(δ)·P·R_rest, P = parent rest frame."""
        from scipy.spatial.transform import Rotation  # scipy imports lazily: registry load stays fast

        T, J = D.shape[:2]
        Dm = Rotation.from_rotvec(D.reshape(-1, 3)).as_matrix().reshape(T, J, 3, 3)
        Rl = np.matmul(np.matmul(self._P.transpose(0, 2, 1)[None], Dm), (self._P @ self._rest_rot)[None])
        th = Rotation.from_matrix(Rl.reshape(-1, 3, 3)).as_rotvec().reshape(T, J, 3)
        # rotation vectors near π have two spellings: keep the one nearest the rest θ (continuity)
        ang = np.linalg.norm(th, axis=-1, keepdims=True)
        alt = th - 2 * np.pi * th / np.maximum(ang, 1e-12)
        pick = (np.linalg.norm(alt - self._rest_theta, axis=-1) < np.linalg.norm(th - self._rest_theta, axis=-1))
        return np.where(pick[..., None] & (ang > 1e-6), alt, th)

    def sample_sequence(self, num_frames: int) -> PoseParams:
        """T frames of Ψ (float32): θ (T,J,3), bones zero, yaw-only r, t inside the arena, s = 1."""
        from scipy.spatial.transform import Rotation

        c = self.sample_controls(num_frames)
        T = int(num_frames)
        ref = self.body.rest_vertices
        theta = torch.as_tensor(self.deltas_to_theta(c["deltas"]), dtype=ref.dtype)
        # Ψ_g: R = R_z(heading) · R_x(-pitch); the pitch pivots about the hip point h
        Rp = Rotation.from_rotvec(np.stack([-c["pitch"], np.zeros(T), np.zeros(T)], 1))
        Ry = Rotation.from_rotvec(np.stack([np.zeros(T), np.zeros(T), c["heading"]], 1))
        Rg = Ry * Rp
        trans = np.zeros((T, 3))
        trans[:, :2] = c["xy"]
        trans += Ry.apply(self._pivot - Rp.apply(self._pivot))
        params = PoseParams(theta=theta, bone_lengths=torch.zeros(T, self.body.num_bone_params, dtype=ref.dtype),
                            rotation=torch.as_tensor(Rg.as_rotvec(), dtype=ref.dtype),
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


__all__ = ["SyntheticPosePrior", "time_split", "SPLITS"]
