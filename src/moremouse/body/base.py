"""The articulated body-model interface shared by every registered body model.

Pose parameters follow MoReMouse / MAMMAL: Ψ = {θ, B, r, t, s} with local part Ψ_l = {θ, B}
(per-joint axis-angle rotations and bone-length parameters) and global part Ψ_g = {r, t, s}.
Outputs are in millimetres in the model's canonical frame (z up, head towards -y, +x = the
animal's left), then moved by Ψ_g: V = s · R(r) · V_lbs + t.
"""

from __future__ import annotations

import abc
from dataclasses import dataclass, fields, replace
from typing import Optional

import torch
from torch import Tensor, nn


@dataclass
class PoseParams:
    """Batched pose parameters Ψ.

    Attributes:
        theta: (B, J, 3) local joint rotations, axis-angle. For MAMMAL these *replace* the rest
            rotations, so the rest pose is ``model.rest_theta``, not zeros.
        bone_lengths: (B, NB) bone-length parameters (0 = rest lengths).
        rotation: (B, 3) global rotation r, axis-angle.
        translation: (B, 3) global translation t (mm).
        scale: (B, 1) global scale s.
    """

    theta: Tensor
    bone_lengths: Tensor
    rotation: Tensor
    translation: Tensor
    scale: Tensor

    @property
    def batch_size(self) -> int:
        return self.theta.shape[0]

    def local(self) -> "PoseParams":
        """Ψ_l only: the same θ, B with Ψ_g reset (r = 0, t = 0, s = 1)."""
        return replace(self, rotation=torch.zeros_like(self.rotation), translation=torch.zeros_like(self.translation),
                       scale=torch.ones_like(self.scale))

    def to(self, device=None, dtype=None) -> "PoseParams":
        return PoseParams(**{f.name: getattr(self, f.name).to(device=device, dtype=dtype) for f in fields(self)})

    def __getitem__(self, idx) -> "PoseParams":
        out = {}
        for f in fields(self):
            v = getattr(self, f.name)[idx]
            out[f.name] = v.unsqueeze(0) if isinstance(idx, int) else v
        return PoseParams(**out)

    @staticmethod
    def cat(items) -> "PoseParams":
        return PoseParams(**{f.name: torch.cat([getattr(p, f.name) for p in items]) for f in fields(PoseParams)})

    def to_numpy_dict(self) -> dict:
        return {f.name: getattr(self, f.name).detach().cpu().numpy() for f in fields(self)}

    @staticmethod
    def from_numpy_dict(d, dtype=torch.float32) -> "PoseParams":
        try:
            return PoseParams(**{f.name: torch.as_tensor(d[f.name], dtype=dtype) for f in fields(PoseParams)})
        except KeyError as exc:
            raise ValueError(f"pose parameters need keys {[f.name for f in fields(PoseParams)]}; missing {exc}") from exc


@dataclass
class BodyOutput:
    """Posed model.

    Attributes:
        vertices: (B, V, 3) posed vertices (mm).
        joints: (B, J, 3) posed joint positions (mm).
        keypoints: (B, K, 3) regressed keypoints (mm); K = 0 when the model has no regressor.
        transforms: (B, J, 4, 4) skinning transforms G_posed · G_rest⁻¹ (before Ψ_g).
    """

    vertices: Tensor
    joints: Tensor
    keypoints: Tensor
    transforms: Tensor


class BodyModel(nn.Module, abc.ABC):
    """Base class. Subclasses fill the buffers below in ``__init__`` and implement :meth:`forward`.

    Buffers (all float32 / int64 torch tensors, moved by ``.to(device)``):
        rest_vertices (V,3) mm, faces (F,3), uvs (T,2) in [0,1] (v up), uv_faces (F,3) into uvs,
        rest_joints (J,3) mm, parents (J,) with -1 for the root, skin_weights (V,J) dense,
        rest_theta (J,3) the θ that gives the rest pose, texture (H,W,3) in [0,1].
    Attributes:
        joint_names, keypoint_names: lists of str; num_bone_params: NB.
    """

    joint_names: list
    keypoint_names: list
    num_bone_params: int

    @property
    def num_vertices(self) -> int:
        return self.rest_vertices.shape[0]

    @property
    def num_joints(self) -> int:
        return self.rest_joints.shape[0]

    @property
    def num_faces(self) -> int:
        return self.faces.shape[0]

    def rest_params(self, batch_size: int = 1) -> PoseParams:
        """Ψ giving the rest pose at the origin (B copies)."""
        ref = self.rest_vertices
        return PoseParams(
            theta=self.rest_theta.unsqueeze(0).repeat(batch_size, 1, 1),
            bone_lengths=ref.new_zeros(batch_size, self.num_bone_params),
            rotation=ref.new_zeros(batch_size, 3),
            translation=ref.new_zeros(batch_size, 3),
            scale=ref.new_ones(batch_size, 1),
        )

    @abc.abstractmethod
    def forward(self, params: PoseParams) -> BodyOutput:
        """Ψ -> posed vertices, joints, keypoints and skinning transforms (B batched)."""

    def mesh_key(self) -> str:
        """A stable hash of the rest mesh topology + geometry (cache key for embeddings etc.)."""
        import hashlib

        h = hashlib.sha1()
        h.update(self.rest_vertices.detach().cpu().double().numpy().round(6).tobytes())
        h.update(self.faces.detach().cpu().numpy().astype("int64").tobytes())
        return h.hexdigest()[:16]


def apply_global(points: Tensor, params: PoseParams) -> Tensor:
    """Ψ_g on (B,P,3) points: s · R(r) · X + t."""
    from ..geometry.rotations import axis_angle_to_matrix

    R = axis_angle_to_matrix(params.rotation)  # (B,3,3)
    return params.scale[:, None, :] * torch.einsum("bij,bpj->bpi", R, points) + params.translation[:, None, :]
