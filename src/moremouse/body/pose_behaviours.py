"""Behaviour signals for the synthetic pose prior, in canonical anatomical angles.

Every joint gets a delta rotation δ = (pitch about x, roll about y, yaw about z) in the model's
canonical frame (head -y, z up, +x left), applied at that joint. Signs: pitch > 0 lowers the
head end / raises the tail end and swings a leg backwards; yaw > 0 turns the head end towards
+x, the animal's left (so "turn_left" has a positive heading rate).
All signals are sums of sinusoids / smoothstep blends, so they are smooth and bounded.
"""

from __future__ import annotations

from typing import Dict, List

import numpy as np

BEHAVIOURS = ("walk", "turn_left", "turn_right", "rear", "crouch", "groom", "explore")

# per-joint limits (radians) on (pitch, roll, yaw) by group; anything not listed: ±0.15
GROUP_LIMITS = {
    "root": [(-1.2, 0.4), (-0.2, 0.2), (-0.3, 0.3)],
    "spine": [(-0.35, 0.35), (-0.15, 0.15), (-0.35, 0.35)],
    "pelvis": [(-0.3, 0.3), (-0.15, 0.15), (-0.2, 0.2)],
    "neck": [(-0.6, 0.6), (-0.3, 0.3), (-0.6, 0.6)],
    "head": [(-0.6, 0.6), (-0.3, 0.3), (-0.6, 0.6)],
    "tail": [(-0.35, 0.35), (-0.1, 0.1), (-0.35, 0.35)],
    "leg": [(-1.0, 1.0), (-0.3, 0.3), (-0.25, 0.25)],
    "ears": [(-0.2, 0.2), (-0.2, 0.2), (-0.2, 0.2)],
}
LEG_GROUPS = ("leg_fl", "leg_fr", "leg_hl", "leg_hr")
GAIT_PHASE = {"leg_fl": 0.0, "leg_hr": 0.0, "leg_fr": np.pi, "leg_hl": np.pi}  # trot: diagonal pairs


def smooth_noise(t: np.ndarray, rng: np.random.Generator, max_hz: float, k: int = 6) -> np.ndarray:
    """(T,) sum of k random low-frequency sinusoids, bounded in [-1,1]."""
    f = rng.uniform(0.05, max_hz, k)
    ph = rng.uniform(0, 2 * np.pi, k)
    a = rng.uniform(0.5, 1.0, k)
    a /= a.sum()
    return (a[None] * np.sin(2 * np.pi * f[None] * t[:, None] + ph[None])).sum(1)


def behaviour_weights(num_frames: int, fps: float, rng: np.random.Generator, min_s: float = 1.0,
                      max_s: float = 4.0, blend_s: float = 0.4) -> np.ndarray:
    """(T,NB) behaviour weights (rows sum to 1): random segments, smoothstep cross-fades."""
    T = num_frames
    bounds, names, t = [0.0], [], 0.0
    probs = np.array([0.3, 0.12, 0.12, 0.12, 0.1, 0.09, 0.15])
    prev = -1
    while t < T / fps:
        p = probs.copy()
        if prev >= 0:
            p[prev] = 0.0  # a new segment always changes behaviour
        prev = int(rng.choice(len(BEHAVIOURS), p=p / p.sum()))
        names.append(prev)
        t += rng.uniform(min_s, max_s)
        bounds.append(t)
    tt = np.arange(T) / fps
    W = np.zeros((T, len(BEHAVIOURS)))
    for i, b in enumerate(names):
        lo = _smoothstep((tt - bounds[i] + blend_s / 2) / blend_s) if i > 0 else np.ones(T)
        hi = 1 - _smoothstep((tt - bounds[i + 1] + blend_s / 2) / blend_s)
        W[:, b] += lo * hi
    return W / np.maximum(W.sum(1, keepdims=True), 1e-9)


def _smoothstep(x):
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3 - 2 * x)


def body_pitch(W: np.ndarray, t: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """(T,) upward pitch of the whole body (rad) about the hips: rearing and sitting to groom."""
    w = {b: W[:, i] for i, b in enumerate(BEHAVIOURS)}
    return 0.85 * w["rear"] * (0.85 + 0.15 * smooth_noise(t, rng, 0.3)) + 0.35 * w["groom"]


def joint_limits(groups: Dict[str, List[int]], num_joints: int) -> np.ndarray:
    """(J,3,2) lower/upper limit of each joint's (pitch, roll, yaw) delta."""
    lim = np.tile(np.array([-0.15, 0.15]), (num_joints, 3, 1))
    for g, ids in groups.items():
        key = "leg" if g in LEG_GROUPS else g
        if key in GROUP_LIMITS and ids:
            lim[ids] = np.array(GROUP_LIMITS[key])
    if groups.get("tail"):
        lim[groups["tail"][0], 0] = (-0.4, 1.1)  # the tail base counters the rearing pitch
    return lim


def behaviour_deltas(groups: Dict[str, List[int]], num_joints: int, W: np.ndarray, t: np.ndarray,
                     speed: np.ndarray, turn: np.ndarray, gait_phase: np.ndarray, pitch: np.ndarray,
                     rng: np.random.Generator) -> np.ndarray:
    """(T,J,3) per-joint canonical delta angles for behaviour weights W (T,NB); ``pitch`` (T,) is the
    global body pitch from :func:`body_pitch` that legs and tail compensate."""
    T = len(t)
    w = {b: W[:, i] for i, b in enumerate(BEHAVIOURS)}
    D = np.zeros((T, num_joints, 3))
    P, R, Y = 0, 1, 2

    def spread(ids, comp, value):  # distribute a group angle evenly over the group's joints
        if ids:
            D[:, ids, comp] += value[:, None] / len(ids)

    sitting = pitch / 0.85  # the body itself is pitched up globally (see body_pitch)
    spine = groups.get("spine", [])
    spread(spine, Y, 0.35 * turn + 0.12 * smooth_noise(t, rng, 0.5) * (w["explore"] + w["walk"]))
    spread(spine, P, 0.45 * w["crouch"] - 0.15 * w["rear"] + 0.04 * np.sin(2 * gait_phase) * (speed / 150))
    head = groups.get("neck", []) + groups.get("head", [])[:1]
    look = smooth_noise(t, rng, 0.6)
    spread(head, Y, 0.7 * look * (w["explore"] + 0.5 * w["rear"]) + 0.3 * turn
           + 0.25 * np.sin(2 * np.pi * 4.0 * t) * w["groom"])
    sniff = 0.04 * np.sin(2 * np.pi * 8.0 * t)
    spread(head, P, 0.7 * w["groom"] + 0.35 * w["crouch"] - 0.35 * w["rear"] + sniff * w["explore"]
           + 0.2 * smooth_noise(t, rng, 0.5) * w["explore"] + 0.12 * np.sin(2 * np.pi * 3.0 * t) * w["groom"])
    spread(head, R, 0.15 * smooth_noise(t, rng, 0.4))
    for g in ("ears",):
        ids = groups.get(g, [])
        if ids:
            D[:, ids, P] += 0.12 * smooth_noise(t, rng, 1.0)[:, None]
    tail = groups.get("tail", [])
    if tail:
        n = len(tail)
        k = np.arange(n)[None]
        wave = np.sin(2 * np.pi * 0.8 * t[:, None] - 0.45 * k)
        amp = (0.6 + 0.4 * (w["walk"] + w["turn_left"] + w["turn_right"]))[:, None]
        D[:, tail, Y] += (0.5 * wave * amp + 0.4 * smooth_noise(t, rng, 0.3)[:, None] - 0.3 * turn[:, None]) / n * 2
        # pitch > 0 lifts the tail end: carried slightly raised when moving, never pushed into the floor
        lift = 0.25 * (w["walk"] + w["turn_left"] + w["turn_right"]) + 0.1 * (1 + smooth_noise(t, rng, 0.2))
        D[:, tail, P] += lift[:, None] / n * 2
        D[:, tail[0], P] += 0.9 * sitting  # keep the tail on the floor when the body pitches up
    stride = np.clip(speed / 100.0, 0, 1.2)
    for g in LEG_GROUPS:
        ids = groups.get(g, [])
        if not ids:
            continue
        hind = g.startswith("leg_h")
        ph = gait_phase + GAIT_PHASE[g]
        swing = 0.45 * stride * np.sin(ph)
        flex = 0.35 * stride * np.maximum(0, np.cos(ph))  # lift the leg during its swing phase
        posture = (0.85 if hind else -0.5) * sitting + (0.35 if hind else -0.3) * w["crouch"]
        if not hind:
            posture = posture - 0.6 * w["groom"] + 0.25 * np.sin(2 * np.pi * 4.0 * t) * w["groom"]
        D[:, ids[0], P] += swing + posture
        if len(ids) > 1:
            D[:, ids[1], P] += (-1 if hind else 1) * (flex + 0.4 * w["crouch"]) - 0.3 * posture
        if len(ids) > 2:
            D[:, ids[2], P] += -0.5 * swing - 0.3 * posture
        D[:, ids[0], R] += 0.08 * smooth_noise(t, rng, 0.5)
    return D
