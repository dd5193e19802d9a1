"""Skeleton of the built-in procedural mouse: C57BL/6 adult proportions in mm.

Canonical frame as MAMMAL: head towards -y, z up, +x = the animal's left, paws at z ≈ 0.
Snout tip to tail base ≈ 95 mm, tail ≈ 80 mm. Each joint carries the radius of the body
surface around it (round-cone skin between a joint and its parent).
"""

from __future__ import annotations

from typing import Dict, List, Tuple

import numpy as np

TAIL_JOINTS = 12
TAIL_LEN_MM = 80.0

# bone-length groups (index into bone_lengths): the joint's parent offset is scaled by group g
BONE_GROUPS = ("spine", "tail", "head", "fore_leg", "hind_leg", "ear")


def _joints() -> List[Tuple[str, str, Tuple[float, float, float], float, str]]:
    """(name, parent, position mm, skin radius mm, bone group) in topological order."""
    J = [
        ("root", "", (0.0, 4.0, 19.0), 12.0, ""),
        ("lumbar", "root", (0.0, 20.0, 19.0), 11.5, "spine"),
        ("pelvis", "lumbar", (0.0, 33.0, 17.0), 10.0, "spine"),
    ]
    tail_base = np.array([0.0, 45.0, 13.0])
    for k in range(TAIL_JOINTS):
        f = k / (TAIL_JOINTS - 1)
        # tail droops from the base to the floor, then runs along it
        pos = tail_base + np.array([0.0, TAIL_LEN_MM * f, -11.0 * min(1.0, 2.2 * f)])
        J.append((f"tail_{k}", "pelvis" if k == 0 else f"tail_{k - 1}", tuple(pos), 1.9 - 0.8 * f, "tail"))
    for side, sx in (("l", 1.0), ("r", -1.0)):
        J += [
            (f"hip_{side}", "pelvis", (8.0 * sx, 33.0, 12.0), 5.0, "hind_leg"),
            (f"knee_{side}", f"hip_{side}", (10.5 * sx, 25.0, 7.0), 3.4, "hind_leg"),
            (f"ankle_{side}", f"knee_{side}", (10.5 * sx, 37.0, 3.2), 1.9, "hind_leg"),
            (f"hind_paw_{side}", f"ankle_{side}", (10.5 * sx, 25.0, 1.4), 1.4, "hind_leg"),
        ]
    J += [
        ("thorax_0", "root", (0.0, -9.0, 19.0), 11.5, "spine"),
        ("thorax_1", "thorax_0", (0.0, -20.0, 18.5), 10.5, "spine"),
        ("neck", "thorax_1", (0.0, -28.0, 19.0), 8.8, "spine"),
        ("head", "neck", (0.0, -35.0, 20.0), 8.2, "head"),
        ("snout", "head", (0.0, -44.0, 16.0), 4.6, "head"),
        ("snout_end", "snout", (0.0, -50.0, 13.5), 1.8, "head"),
    ]
    for side, sx in (("l", 1.0), ("r", -1.0)):
        J += [
            (f"ear_{side}", "head", (5.5 * sx, -33.0, 26.0), 2.0, "ear"),
            (f"ear_tip_{side}", f"ear_{side}", (10.0 * sx, -31.5, 31.0), 4.0, "ear"),
        ]
    for side, sx in (("l", 1.0), ("r", -1.0)):
        J += [
            (f"shoulder_{side}", "thorax_1", (6.5 * sx, -18.0, 11.0), 3.8, "fore_leg"),
            (f"elbow_{side}", f"shoulder_{side}", (7.5 * sx, -14.0, 6.0), 2.3, "fore_leg"),
            (f"wrist_{side}", f"elbow_{side}", (7.5 * sx, -20.0, 2.4), 1.5, "fore_leg"),
            (f"fore_paw_{side}", f"wrist_{side}", (7.5 * sx, -24.5, 1.2), 1.2, "fore_leg"),
        ]
    return J


def skeleton():
    """Returns names (J,), parents (J,) int, positions (J,3) mm, radii (J,), bone_group (J,) int."""
    J = _joints()
    names = [j[0] for j in J]
    index = {n: i for i, n in enumerate(names)}
    parents = np.array([index[j[1]] if j[1] else -1 for j in J], dtype=np.int64)
    pos = np.array([j[2] for j in J], dtype=np.float64)
    radii = np.array([j[3] for j in J], dtype=np.float64)
    group = np.array([BONE_GROUPS.index(j[4]) if j[4] else -1 for j in J], dtype=np.int64)
    return names, parents, pos, radii, group


def joint_groups(names) -> Dict[str, List[int]]:
    """Anatomical groups by joint name (used by the pose prior and the texture)."""
    idx = {n: i for i, n in enumerate(names)}
    pick = lambda *ns: [idx[n] for n in ns if n in idx]  # noqa: E731
    tail = [idx[n] for n in names if n.startswith("tail_")]
    g = {
        "root": pick("root"),
        "spine": pick("lumbar", "thorax_0", "thorax_1"),
        "pelvis": pick("pelvis"),
        "neck": pick("neck"),
        "head": pick("head", "snout"),
        "snout": pick("snout", "snout_end"),
        "ears": pick("ear_l", "ear_tip_l", "ear_r", "ear_tip_r"),
        "tail": tail,
        "paws": pick("fore_paw_l", "fore_paw_r", "hind_paw_l", "hind_paw_r", "wrist_l", "wrist_r",
                     "ankle_l", "ankle_r"),
    }
    for side, s in (("l", "l"), ("r", "r")):
        g[f"leg_f{side}"] = pick(f"shoulder_{s}", f"elbow_{s}", f"wrist_{s}", f"fore_paw_{s}")
        g[f"leg_h{side}"] = pick(f"hip_{s}", f"knee_{s}", f"ankle_{s}", f"hind_paw_{s}")
    return g


#: 22 keypoints (MOUSE22_NAMES order) as means of procedural joints
KEYPOINT_JOINTS = {
    "left_ear_tip": ["ear_tip_l"], "right_ear_tip": ["ear_tip_r"], "nose": ["snout_end"], "neck": ["neck"],
    "body_middle": ["root"], "tail_root": ["tail_0"], "tail_middle": [f"tail_{TAIL_JOINTS // 2}"],
    "tail_end": [f"tail_{TAIL_JOINTS - 1}"],
    "left_paw": ["fore_paw_l"], "left_paw_end": ["wrist_l"], "left_elbow": ["elbow_l"], "left_shoulder": ["shoulder_l"],
    "right_paw": ["fore_paw_r"], "right_paw_end": ["wrist_r"], "right_elbow": ["elbow_r"],
    "right_shoulder": ["shoulder_r"],
    "left_foot": ["hind_paw_l"], "left_knee": ["ankle_l"], "left_hip": ["knee_l"],
    "right_foot": ["hind_paw_r"], "right_knee": ["ankle_r"], "right_hip": ["knee_r"],
}
