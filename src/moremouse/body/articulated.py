"""Shared forward pass for tree-skinned body models (MAMMAL, procedural, Google).

Local pose: joint j's local linear part is ``R(θ_j)`` (θ *replaces* the rest rotation, so the
rest pose is ``rest_theta``), optionally times a diagonal "deformer" scale, and its offset is the
rest offset (parent frame) times the bone-length scale ``sigmoid(b_g) + 0.5`` of its group ``g``
(group -1 = unscaled; b = 0 gives scale 1). Then Ψ_g with column vectors: V = s · R(r) · V_lbs + t.
"""

from __future__ import annotations

from typing import Dict, List, Optional, Sequence

import numpy as np
import torch
from torch import Tensor

from ..geometry.rotations import axis_angle_to_matrix, matrix_to_axis_angle
from .base import BodyModel, BodyOutput, PoseParams, apply_global
from .lbs import forward_kinematics, rigid_inverse, skin_vertices, tree_levels

# logit(0.4): shifts MAMMAL's chest deformer sigmoid(x)*2+0.2 so that x = 0 gives scale 1.0
CHEST_SHIFT = float(np.log(0.4 / 0.6))


class ArticulatedBody(BodyModel):
    """BodyModel with the common FK/LBS forward. Subclasses call :meth:`_setup` with numpy arrays.

    Extra buffers: rest_offsets (J,3) parent-frame offsets (mm), bone_group (J,) long in
    [-1, NB), rest_rot (J,3,3), G_rest_inv (J,4,4), kp_vert (K,V), kp_joint (K,J) keypoint regressor.
    """

    deformer_joint: int = -1  # joint whose local frame gets the anisotropic chest deformer (-1: none)
    deformer_param: int = -1  # index into bone_lengths of the deformer parameter

    def _setup(self, *, vertices, faces, uvs, uv_faces, parents, rest_rot, rest_offsets, weights, bone_group,
               num_bone_params: int, joint_names: Sequence[str], keypoint_names: Sequence[str],
               kp_vert=None, kp_joint=None, texture=None, groups: Optional[Dict[str, List[int]]] = None) -> None:
        f32 = torch.float32
        V, J = len(vertices), len(parents)
        self.joint_names = list(joint_names)
        self.keypoint_names = list(keypoint_names)
        self.num_bone_params = int(num_bone_params)
        self._groups = {k: list(v) for k, v in (groups or {}).items()}
        self.register_buffer("rest_vertices", torch.as_tensor(np.asarray(vertices), dtype=f32))
        self.register_buffer("faces", torch.as_tensor(np.asarray(faces), dtype=torch.long))
        self.register_buffer("uvs", torch.as_tensor(np.asarray(uvs), dtype=f32))
        self.register_buffer("uv_faces", torch.as_tensor(np.asarray(uv_faces), dtype=torch.long))
        self.register_buffer("parents", torch.as_tensor(np.asarray(parents), dtype=torch.long))
        rest_rot_t = torch.as_tensor(np.asarray(rest_rot), dtype=f32)
        self.register_buffer("rest_rot", rest_rot_t)
        self.register_buffer("rest_offsets", torch.as_tensor(np.asarray(rest_offsets), dtype=f32))
        self.register_buffer("bone_group", torch.as_tensor(np.asarray(bone_group), dtype=torch.long))
        self.register_buffer("skin_weights", torch.as_tensor(np.asarray(weights), dtype=f32))
        self._levels = tree_levels(self.parents)
        # rest rotations in double for an accurate rest transform, then stored as float
        rr = torch.as_tensor(np.asarray(rest_rot), dtype=torch.float64)[None]
        G_rest = forward_kinematics(rr, torch.as_tensor(np.asarray(rest_offsets), dtype=torch.float64)[None],
                                    self.parents, self._levels)[0]
        self.register_buffer("rest_joints", G_rest[:, :3, 3].to(f32))
        self.register_buffer("G_rest_inv", rigid_inverse(G_rest).to(f32))
        self.register_buffer("rest_theta", _rotvec_from_rot(np.asarray(rest_rot)))
        K = len(self.keypoint_names)
        self.register_buffer("kp_vert", torch.as_tensor(kp_vert if kp_vert is not None else np.zeros((K, V)), dtype=f32))
        self.register_buffer("kp_joint", torch.as_tensor(kp_joint if kp_joint is not None else np.zeros((K, J)), dtype=f32))
        if texture is None:
            from .texture import fur_texture_for
            size, seed = getattr(self, "_texture_args", (512, 0))
            texture = fur_texture_for(self, size=size, seed=seed)
        self.register_buffer("texture", torch.as_tensor(np.asarray(texture), dtype=f32))

    # -- API -----------------------------------------------------------------------------------
    def joint_groups(self) -> Dict[str, List[int]]:
        """Joint indices per anatomical group (spine, head, tail, leg_fl/fr/hl/hr, ears, ...)."""
        return {k: list(v) for k, v in self._groups.items()}

    def bone_scales(self, bone_lengths: Tensor) -> Tensor:
        """(B,NB) bone-length params -> (B,J) per-joint offset scales."""
        B = bone_lengths.shape[0]
        groups = self.bone_group
        ones = bone_lengths.new_ones(B, groups.shape[0])
        if self.num_bone_params == 0:
            return ones
        s = torch.sigmoid(bone_lengths) + 0.5
        valid = groups >= 0
        return torch.where(valid[None], s[:, groups.clamp_min(0)], ones)

    def local_linear(self, theta: Tensor, bone_lengths: Tensor) -> Tensor:
        """(B,J,3) θ, (B,NB) bones -> (B,J,3,3) local linear parts (rotations × optional deformer)."""
        R = axis_angle_to_matrix(theta)
        if self.deformer_joint >= 0:
            c = torch.sigmoid(bone_lengths[:, self.deformer_param] + CHEST_SHIFT) * 2 + 0.2  # (B,)
            d = torch.stack([c.rsqrt(), c, c.rsqrt()], -1)  # stretch along local y, keep volume
            j = self.deformer_joint
            R = torch.cat([R[:, :j], (R[:, j] * d[:, None, :]).unsqueeze(1), R[:, j + 1:]], 1)
        return R

    def world_transforms(self, params: PoseParams) -> Tensor:
        """(B,J,4,4) posed joint transforms before Ψ_g (FK only, no skinning: cheap for long sequences)."""
        offsets = self.rest_offsets[None] * self.bone_scales(params.bone_lengths)[..., None]
        return forward_kinematics(self.local_linear(params.theta, params.bone_lengths), offsets, self.parents,
                                  self._levels)

    def forward(self, params: PoseParams) -> BodyOutput:
        """Ψ -> posed vertices (B,V,3), joints (B,J,3), keypoints (B,K,3) in mm, transforms (B,J,4,4)."""
        theta = params.theta
        if theta.dim() != 3 or theta.shape[1:] != (self.num_joints, 3):
            raise ValueError(f"theta must be (B,{self.num_joints},3), got {tuple(theta.shape)}")
        if params.bone_lengths.shape[-1] != self.num_bone_params:
            raise ValueError(f"bone_lengths must be (B,{self.num_bone_params}), got {tuple(params.bone_lengths.shape)}")
        G = self.world_transforms(params)
        A = G @ self.G_rest_inv
        verts = skin_vertices(A, self.rest_vertices, self.skin_weights)
        joints = G[..., :3, 3]
        kps = torch.einsum("kv,bvc->bkc", self.kp_vert, verts) + torch.einsum("kj,bjc->bkc", self.kp_joint, joints)
        return BodyOutput(vertices=apply_global(verts, params), joints=apply_global(joints, params),
                          keypoints=apply_global(kps, params), transforms=A)

    def pink_weight(self) -> Tensor:
        """(V,) how much each vertex belongs to the hairless parts (ears, paws, tail, snout)."""
        idx = sorted({j for g in ("ears", "paws", "tail", "snout") for j in self._groups.get(g, [])})
        if not idx:
            return self.rest_vertices.new_zeros(self.num_vertices)
        return self.skin_weights[:, idx].sum(-1).clamp(0, 1)


def _rotvec_from_rot(R: np.ndarray) -> Tensor:
    """(J,3,3) rest rotations -> (J,3) float32 axis-angle (converted in double)."""
    return matrix_to_axis_angle(torch.as_tensor(np.asarray(R), dtype=torch.float64)).to(torch.float32)


def joint_regressor(names: Sequence[str], joint_names: Sequence[str], num_vertices: int,
                    spec: Dict[str, Sequence[str]]):
    """Keypoints as means of named joints: spec {keypoint: [joint names]} -> (kp_vert (K,V), kp_joint (K,J))."""
    index = {n: i for i, n in enumerate(joint_names)}
    kj = np.zeros((len(names), len(joint_names)))
    for k, name in enumerate(names):
        ids = [index[j] for j in spec[name]]
        kj[k, ids] = 1.0 / len(ids)
    return np.zeros((len(names), num_vertices)), kj
