"""``google``: the rigged mouse of google/mouse-pose-analysis (Hu et al. 2023), 18 joints, 5208 vertices.

Frame: the file name says "y forward, z up", but the data put the Head joint at y = 0.11 and
TailBase at y = 0.92 with LeftHip at larger x than RightHip, i.e. already head -y, +x left,
z up, as MAMMAL. So no rotation is needed; the mesh is only re-centred (root joint at x = 0, bbox
centre at y = 0; z kept so the paws stay on the floor).
Units: the mesh is 0.89 × 0.33 × 0.20 (snout to rump × width × height). Read as decimetres
(the same unit as MAMMAL's files) that is 89 × 33 × 20 mm, an adult mouse body without tail;
metres or centimetres would give a 0.9 m or 9 mm mouse. So the scale is ×100 to mm.
The faces are wound inwards in the file (94 % of normals point to the centroid): they are flipped.
No UVs in the file: cylindrical charts per limb/body part (shared with the procedural model).
"""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import numpy as np

from ..errors import InputError
from ..registry import register
from ..utils.files import existing_file, read_text
from ..utils.obj import read_obj_mesh
from ..utils.paths import asset
from .articulated import ArticulatedBody
from .keypoints import MOUSE22_NAMES
from .procedural_skin import uv_atlas

DM_TO_MM = 100.0
BONE_GROUPS = ("axial", "limbs")
_LIMBS = {"LeftHip", "LeftLeg", "LeftAnkle", "RightHip", "RightLeg", "RightAnkle",
          "LeftShoulder", "LeftArm", "LeftWrist", "RightShoulder", "RightArm", "RightWrist"}
KEYPOINT_JOINTS = {
    "left_ear_tip": ["Head"], "right_ear_tip": ["Head"], "neck": ["Neck"], "body_middle": ["UpperSpine"],
    "tail_root": ["TailBase"], "tail_middle": ["TailBase"], "tail_end": ["TailBase"],
    "left_paw": ["LeftWrist"], "left_paw_end": ["LeftWrist"], "left_elbow": ["LeftArm"],
    "left_shoulder": ["LeftShoulder"], "right_paw": ["RightWrist"], "right_paw_end": ["RightWrist"],
    "right_elbow": ["RightArm"], "right_shoulder": ["RightShoulder"],
    "left_foot": ["LeftAnkle"], "left_knee": ["LeftLeg"], "left_hip": ["LeftHip"],
    "right_foot": ["RightAnkle"], "right_knee": ["RightLeg"], "right_hip": ["RightHip"],
}  # "nose" is the most anterior vertex


def _read_bones(path: Path):
    what = "Google bone config (rows name,id,parent,x,y,z)"
    names, parents, pos = [], [], []
    for ln, line in enumerate(read_text(path, what).splitlines(), 1):
        if not line.strip() or line.startswith("#"):
            continue
        p = line.split(",")
        try:
            if len(p) != 6:
                raise ValueError("6 fields needed")
            parents.append(int(p[2]))
            pos.append([float(x) for x in p[3:]])
        except ValueError:
            raise InputError(f"{path}:{ln}: expected a 'name,id,parent,x,y,z' row, got {line!r}") from None
        names.append(p[0])
    if not names:
        raise InputError(f"{path}: no bone rows (expected {what})")
    parents = np.asarray(parents)
    parents[0] = -1  # the file marks the root as its own parent
    return names, parents, np.asarray(pos)


def _read_weights(path: Path) -> np.ndarray:
    existing_file(path, "Google skinning weights (rows 'vertex_id,w_0..w_17')")
    try:
        return np.loadtxt(path, delimiter=",", ndmin=2)
    except ValueError as exc:  # also UnicodeDecodeError of a binary file
        raise InputError(f"{path}: not a CSV of skinning weights ({type(exc).__name__}: {exc})") from exc


@register("body", "google")
class GoogleMouse(ArticulatedBody):
    """Google mouse-pose-analysis rigged mesh. Args: model_dir (default: the shared asset folder)."""

    def __init__(self, model_dir: Optional[str] = None, texture_size: int = 512, seed: int = 0):
        super().__init__()
        root = Path(model_dir) if model_dir else asset("other/google_mouse_pose_analysis")
        mesh = read_obj_mesh(root / "simplified_skin_yf_zu.obj", dtype=np.float64, what="Google mouse mesh")
        v, f = mesh["vertices"], mesh["faces"]
        names, parents, pos = _read_bones(root / "bone_config_world.csv")
        wpath = root / "vertex_weights_simplified_skin.csv"
        W = _read_weights(wpath)
        if W.shape != (len(v), len(names) + 1):
            raise InputError(f"{wpath}: expected shape ({len(v)}, {len(names) + 1}), got {W.shape}")
        W = W[np.argsort(W[:, 0]), 1:]
        W = W / W.sum(1, keepdims=True)
        shift = np.array([pos[0, 0], 0.5 * (v[:, 1].min() + v[:, 1].max()), 0.0])
        v, pos = (v - shift) * DM_TO_MM, (pos - shift) * DM_TO_MM
        f = f[:, [0, 2, 1]]  # outward winding
        offsets = pos.copy()
        offsets[1:] = pos[1:] - pos[parents[1:]]
        group = np.array([-1 if i == 0 else BONE_GROUPS.index("limbs" if n in _LIMBS else "axial")
                          for i, n in enumerate(names)])
        idx = {n: i for i, n in enumerate(names)}
        kp_v, kp_j = np.zeros((22, len(v))), np.zeros((22, len(names)))
        for k, kn in enumerate(MOUSE22_NAMES):
            if kn == "nose":
                kp_v[k, v[:, 1].argmin()] = 1.0
            else:
                ids = [idx[j] for j in KEYPOINT_JOINTS[kn]]
                kp_j[k, ids] = 1.0 / len(ids)
        groups = {"root": [0], "spine": [idx["UpperSpine"], idx["LowerSpine"]], "pelvis": [],
                  "neck": [idx["Neck"]], "head": [idx["Head"]], "tail": [idx["TailBase"]], "ears": [], "snout": [],
                  "paws": [idx[n] for n in ("LeftAnkle", "RightAnkle", "LeftWrist", "RightWrist")]}
        for key, side in (("l", "Left"), ("r", "Right")):
            groups[f"leg_f{key}"] = [idx[side + n] for n in ("Shoulder", "Arm", "Wrist")]
            groups[f"leg_h{key}"] = [idx[side + n] for n in ("Hip", "Leg", "Ankle")]
        chart = np.arange(len(names))
        for g in ("leg_fl", "leg_fr", "leg_hl", "leg_hr"):
            chart[groups[g]] = groups[g][0]
        uvs, uv_faces = uv_atlas(v, f, W, chart)
        self._texture_args = (int(texture_size), int(seed))
        self._setup(vertices=v, faces=f, uvs=uvs, uv_faces=uv_faces, parents=parents,
                    rest_rot=np.repeat(np.eye(3)[None], len(names), 0), rest_offsets=offsets, weights=W,
                    bone_group=group, num_bone_params=len(BONE_GROUPS), joint_names=names,
                    keypoint_names=MOUSE22_NAMES, kp_vert=kp_v, kp_joint=kp_j, groups=groups)
