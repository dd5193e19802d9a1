"""``mammal``: the MAMMAL articulated mouse (An et al. 2023; mesh of Bolaños et al. 2021).

140 joints, 14522 vertices (13060 without the mouth interior; the paper reports 13059, see
configs/body/mammal.yaml), 21 bone
parameters = 20 bone-length groups (scale ``sigmoid(b)+0.5`` on the joint's parent offset,
group = ``bone_length_mapper - 1``, ids ≤ 0 unscaled) + the chest deformer on joint 119
(``c = sigmoid(b_20 + logit 0.4)·2 + 0.2`` along local y, ``1/√c`` on x and z).

Deviations from MAMMAL's own code, so that Ψ = rest_params() reproduces ``t_pose_joints``:
the chest sigmoid is shifted so b = 0 gives c = 1 (MAMMAL's gives 1.2), and joint 1's offset is
kept (MAMMAL's fitter zeroes it). Global pose uses column vectors V = s·R(r)·V_lbs + t like
``base.apply_global``; MAMMAL writes ``V_lbs @ R`` (row vectors), i.e. its r is our -r.
Skinning rows (0.996..1.002 in the files) are normalised to 1. Files are in decimetres; everything here is in mm (×100).
"""

from __future__ import annotations

from pathlib import Path
from typing import Dict, List, Optional

import numpy as np
import torch

from ..errors import ConfigError, InputError
from ..registry import register
from ..utils.paths import asset
from .articulated import ArticulatedBody
from .keypoints import MOUSE22_NAMES
from .mammal_io import load_mammal_dir
from .texture import load_uv_texture

DM_TO_MM = 100.0
CHEST_JOINT = 119
NUM_LENGTH_GROUPS = 20


def mouth_interior_vertices(vertices: np.ndarray, faces: np.ndarray, touch_mm: float = 1.0) -> np.ndarray:
    """(V,) bool: vertices of the closed parts inside the mouth (teeth, tongue).

    The mesh is the body (largest component, open at eye sockets and mouth) plus small closed
    parts. The eyeballs fill the eye sockets, so they touch the body's boundary loops (≈0.1 mm);
    the mouth parts stay ≥ 3 mm away from them. Components not touching the boundary are dropped.
    """
    import scipy.sparse as sp
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree

    n = len(vertices)
    adj = sp.coo_matrix((np.ones(faces.size), (faces.ravel(), np.roll(faces, 1, 1).ravel())), shape=(n, n))
    _, lab = connected_components(adj, directed=False)
    body = np.bincount(lab).argmax()
    fb = faces[lab[faces[:, 0]] == body]
    edges = np.sort(np.concatenate([fb[:, [0, 1]], fb[:, [1, 2]], fb[:, [2, 0]]]), axis=1)
    uniq, counts = np.unique(edges, axis=0, return_counts=True)
    boundary = np.unique(uniq[counts == 1])
    drop = np.zeros(n, dtype=bool)
    if len(boundary) == 0:
        return drop | (lab != body)
    dist, _ = cKDTree(vertices[boundary]).query(vertices)
    for c in np.unique(lab):
        m = lab == c
        if c != body and dist[m].min() > touch_mm:
            drop |= m
    return drop


def mammal_joint_groups(names: List[str]) -> Dict[str, List[int]]:
    """Anatomical joint groups by MAMMAL joint name."""
    idx = {n: i for i, n in enumerate(names)}
    pick = lambda *ns: [idx[n] for n in ns if n in idx]  # noqa: E731
    tail = [idx[f"tail_{k}"] for k in range(10) if f"tail_{k}" in idx]
    paws = [i for n, i in idx.items() if ("paw" in n)]
    g = {
        "root": pick("root"),
        "spine": pick("lumbar_vertebrae_0", "lumbar_vertebrae_1", "lumbar_vertebrae_2", "lumbar_vertebrae_3",
                      "thoracic_vertebrae_0", "thoracic_vertebrae_1", "thoracic_vertebrae_2"),
        "pelvis": pick("perlvis_l", "perlvis_r"),
        "neck": pick("cervical_vertebrae_0", "cervical_vertebrae_1"),
        "head": pick("skull"),
        "snout": pick("snout", "snout_end"),
        "jaw": pick("mandible"),
        "ears": [i for n, i in idx.items() if n.startswith("ear")],
        "tail": tail,
        "paws": paws,
    }
    for s in ("l", "r"):
        g[f"leg_f{s}"] = pick(f"scapula_{s}", f"humerus_{s}", f"ulna_{s}", f"fore_paw_{s}")
        g[f"leg_h{s}"] = pick(f"femur_{s}", f"tibia_{s}", f"hind_paw_{s}")
    return g


def load_texture(path) -> np.ndarray:
    """(H,W,3) float [0,1] image at the file's full bit depth (16-bit PNGs keep 16 bits)."""
    from ..utils.images import read_image

    return read_image(Path(path), "texture image", channels=3)


@register("body", "mammal")
class MammalMouse(ArticulatedBody):
    """MAMMAL mouse model.

    Args:
        model_dir: folder in the MAMMAL format (default: shared assets ``mammal_mouse``).
        drop_mouth_interior: remove teeth/tongue parts (14522 -> 13060 vertices, re-indexed).
        texture_path: optional RGB texture for the model's UVs: an image path or a name of
            :data:`~moremouse.body.texture.MAMMAL_UV_TEXTURES` (``real``: the real-frame texture of the
            assets); default a procedural dark fur.
        texture_rows: ``v_up`` / ``v_down``, how the texture's rows run along v (null = the named
            texture's own order, v_up for a path).
        load_pkl: also read ``mouse.pkl`` and check it matches the text files.
    """

    deformer_joint = CHEST_JOINT
    deformer_param = NUM_LENGTH_GROUPS

    def __init__(self, model_dir: Optional[str] = None, drop_mouth_interior: bool = False,
                 texture_path: Optional[str] = None, load_pkl: bool = False, texture_rows: Optional[str] = None):
        super().__init__()
        if texture_rows is not None and not texture_path:
            raise ConfigError("body.texture_rows needs body.texture_path (the procedural fur follows the UVs itself)")
        root = Path(model_dir) if model_dir else asset("mammal_mouse")
        d = load_mammal_dir(root, with_pkl=load_pkl)
        if load_pkl and not np.allclose(np.asarray(d["pkl"]["vertices"]), d["vertices"]):
            raise InputError(f"{root / 'mouse.pkl'}: vertices differ from mouse_txt/vertices.txt")
        verts = d["vertices"] * DM_TO_MM
        faces, uv_faces, uvs, W = d["faces"], d["uv_faces"], d["uvs"], d["weights"]
        kp_v, kp_j = d["keypoints"]
        self.t_pose_joints = d["t_pose_joints"] * DM_TO_MM  # reference (numpy) for checks
        self.dropped_vertices = np.zeros(len(verts), dtype=bool)
        if drop_mouth_interior:
            drop = mouth_interior_vertices(verts, faces)
            keep_f = ~drop[faces].any(1)
            new_id = np.cumsum(~drop) - 1
            faces = new_id[faces[keep_f]]
            uv_faces = uv_faces[keep_f]
            used_uv = np.unique(uv_faces)
            uv_id = np.full(len(uvs), -1)
            uv_id[used_uv] = np.arange(len(used_uv))
            uvs, uv_faces = uvs[used_uv], uv_id[uv_faces]
            if kp_v[:, drop].any():
                raise InputError(f"{root}: keypoint regressor uses mouth-interior vertices")
            verts, W, kp_v = verts[~drop], W[~drop], kp_v[:, ~drop]
            self.dropped_vertices = drop
        # rows sum to 0.996..1.002 in the files; normalise so the rest pose reproduces the mesh exactly
        W = W / W.sum(1, keepdims=True)
        group = np.where(d["bone_mapper"] > 0, d["bone_mapper"] - 1, -1)
        if group.max() >= NUM_LENGTH_GROUPS:
            raise InputError(f"{root / 'mouse_txt/bone_length_mapper.txt'}: group ids must be ≤ {NUM_LENGTH_GROUPS}")
        self._texture_args = (512, 0)
        self._setup(vertices=verts, faces=faces, uvs=uvs, uv_faces=uv_faces, parents=d["parents"],
                    rest_rot=d["rest_rot"], rest_offsets=d["rest_offsets"] * DM_TO_MM, weights=W, bone_group=group,
                    num_bone_params=NUM_LENGTH_GROUPS + 1, joint_names=d["joint_names"],
                    keypoint_names=MOUSE22_NAMES, kp_vert=kp_v, kp_joint=kp_j,
                    groups=mammal_joint_groups(d["joint_names"]),
                    texture=load_uv_texture(texture_path, texture_rows) if texture_path else None)
        # θ replaces the rest rotations: the file's rotation vectors are the rest pose exactly
        self.rest_theta.copy_(torch.as_tensor(d["rest_rotvec"], dtype=torch.float32))
