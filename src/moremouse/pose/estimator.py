"""The pose estimator (ours, not in the paper): one image -> viewpoint, Ψ_l and the 22 keypoints.

A small convolutional network reads the preprocessed input (RGB and mask, as the reconstruction
network gets it) and predicts

* the input camera's viewpoint in the canonical frame (:mod:`moremouse.pose.viewpoint`: direction
  bins with soft labels plus a roll), i.e. the body's orientation relative to the camera;
* θ as coefficients of a linear basis of the training poses (mean + principal components of the
  flattened axis-angle θ, kept as buffers so the model is rebuilt from its config and state), and
  the bone-length parameters;

and the 22 MOUSE22 keypoints and the posed mesh follow from the body model (:func:`posed_body`),
so keypoints, mesh and surface correspondence are one consistent Ψ.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Dict

import torch
import torch.nn as nn
from torch import Tensor

from ..errors import InputError
from ..registry import register
from .viewpoint import decode_direction, direction_bins, viewpoint_rotation


def _block(cin: int, cout: int) -> nn.Sequential:
    return nn.Sequential(nn.Conv2d(cin, cout, 3, 2, 1, bias=False), nn.BatchNorm2d(cout), nn.ReLU(inplace=True),
                         nn.Conv2d(cout, cout, 3, 1, 1, bias=False), nn.BatchNorm2d(cout), nn.ReLU(inplace=True))


@dataclass
class PoseEstimate:
    """Decoded outputs for B images: ``R`` (B,3,3) world-to-camera viewpoint, ``direction`` (B,3),
    ``roll`` (B,) radians, ``direction_probs`` (B,N), ``theta`` (B,J,3), ``bone_lengths`` (B,NB)."""

    R: Tensor
    direction: Tensor
    roll: Tensor
    direction_probs: Tensor
    theta: Tensor
    bone_lengths: Tensor


@register("pose_estimator", "cnn")
class PoseEstimator(nn.Module):
    """Args:
        num_joints, num_bone_params: the body model's J and NB.
        input_size: side of the (square) preprocessed input.
        width: channels of the first stage (doubled per stage, 4 stride-2 stages).
        num_bins: viewpoint direction bins; sigma_deg: their soft-label width.
        theta_components: size of the θ basis.
        inputs: ``rgb_mask`` (4 channels) or ``mask`` (the silhouette only).
    """

    INPUTS = ("rgb_mask", "mask")

    def __init__(self, num_joints: int, num_bone_params: int, input_size: int = 64, width: int = 32,
                 num_bins: int = 256, sigma_deg: float = 8.0, theta_components: int = 16, hidden: int = 256,
                 inputs: str = "rgb_mask") -> None:
        super().__init__()
        if inputs not in self.INPUTS:
            raise InputError(f"pose_estimator inputs must be one of {self.INPUTS}, got {inputs!r}")
        if input_size % 32:
            raise InputError(f"pose_estimator input_size must be a multiple of 32, got {input_size}")
        self.inputs, self.input_size, self.sigma_deg = inputs, int(input_size), float(sigma_deg)
        cin = 4 if inputs == "rgb_mask" else 1
        w = int(width)
        self.stem = nn.Sequential(nn.Conv2d(cin, w, 3, 2, 1, bias=False), nn.BatchNorm2d(w), nn.ReLU(inplace=True))
        self.stages = nn.Sequential(_block(w, 2 * w), _block(2 * w, 4 * w), _block(4 * w, 8 * w), _block(8 * w, 8 * w))
        side = self.input_size // 32
        self.trunk = nn.Sequential(nn.Flatten(), nn.Linear(8 * w * side * side, hidden), nn.ReLU(inplace=True),
                                   nn.Linear(hidden, hidden), nn.ReLU(inplace=True))
        J, NB, k = int(num_joints), int(num_bone_params), int(theta_components)
        self.num_joints, self.num_bone_params = J, NB
        self.head_dir = nn.Linear(hidden, int(num_bins))
        self.head_roll = nn.Linear(hidden, 2)
        self.head_theta = nn.Linear(hidden, k)
        self.head_bones = nn.Linear(hidden, max(NB, 1))
        self.register_buffer("bins", direction_bins(num_bins))
        self.register_buffer("theta_mean", torch.zeros(J * 3))
        self.register_buffer("theta_basis", torch.zeros(k, J * 3))   # rows: components scaled by their std
        nn.init.zeros_(self.head_theta.weight)
        nn.init.zeros_(self.head_theta.bias)
        nn.init.zeros_(self.head_bones.weight)
        nn.init.zeros_(self.head_bones.bias)

    @torch.no_grad()
    def set_theta_basis(self, thetas: Tensor) -> None:
        """Fit the θ basis to training poses ``thetas`` (N,J,3): mean and the top components,
        each scaled by its standard deviation (so unit coefficients are typical poses)."""
        X = thetas.reshape(len(thetas), -1).double()
        mean = X.mean(0)
        U, S, Vt = torch.linalg.svd(X - mean, full_matrices=False)
        k = self.theta_basis.shape[0]
        std = S[:k] / max(len(X) - 1, 1) ** 0.5
        basis = torch.zeros_like(self.theta_basis, dtype=torch.float64)
        basis[: len(std)] = Vt[:k] * std[:, None]
        self.theta_mean.copy_(mean.float())
        self.theta_basis.copy_(basis.float())

    def theta_coefficients(self, thetas: Tensor) -> Tensor:
        """(N,k) least-squares basis coefficients of poses (N,J,3)."""
        X = thetas.reshape(len(thetas), -1) - self.theta_mean
        return torch.linalg.lstsq(self.theta_basis.t(), X.t()).solution.t()

    def network_input(self, rgb: Tensor, mask: Tensor) -> Tensor:
        """(B,C,S,S) network input from ``rgb`` (B,S,S,3) in [0,1] and ``mask`` (B,S,S,1)."""
        if rgb.dim() != 4 or mask.dim() != 4 or rgb.shape[1:3] != (self.input_size, self.input_size):
            raise InputError(f"pose_estimator expects (B,{self.input_size},{self.input_size},3) images and "
                             f"(B,S,S,1) masks, got {tuple(rgb.shape)} and {tuple(mask.shape)}")
        m = mask.permute(0, 3, 1, 2)
        if self.inputs == "mask":
            return m * 2 - 1
        return torch.cat([rgb.permute(0, 3, 1, 2) * 2 - 1, m * 2 - 1], 1)

    def forward(self, images: Tensor) -> Dict[str, Tensor]:
        """``images`` (B,C,S,S) from :meth:`network_input` -> raw outputs ``direction_logits`` (B,N),
        ``roll`` (B,2) (unnormalised cos, sin), ``theta_coeffs`` (B,k), ``bone_lengths`` (B,NB)."""
        h = self.trunk(self.stages(self.stem(images)))
        return {"direction_logits": self.head_dir(h), "roll": self.head_roll(h),
                "theta_coeffs": self.head_theta(h), "bone_lengths": self.head_bones(h)[:, : self.num_bone_params]}

    def theta_from_coeffs(self, coeffs: Tensor) -> Tensor:
        """(B,J,3) θ of basis coefficients (B,k)."""
        return (self.theta_mean + coeffs @ self.theta_basis).reshape(len(coeffs), self.num_joints, 3)

    def decode(self, out: Dict[str, Tensor]) -> PoseEstimate:
        d = decode_direction(out["direction_logits"], self.bins)
        roll = torch.atan2(out["roll"][:, 1], out["roll"][:, 0])
        return PoseEstimate(R=viewpoint_rotation(d, roll), direction=d, roll=roll,
                            direction_probs=torch.softmax(out["direction_logits"], -1),
                            theta=self.theta_from_coeffs(out["theta_coeffs"]), bone_lengths=out["bone_lengths"])

    @torch.no_grad()
    def estimate(self, rgb: Tensor, mask: Tensor) -> PoseEstimate:
        """Decoded estimate for preprocessed inputs ``rgb`` (B,S,S,3) and ``mask`` (B,S,S,1)."""
        was = self.training
        self.eval()
        try:
            dev = self.bins.device
            return self.decode(self(self.network_input(rgb.to(dev).float(), mask.to(dev).float())))
        finally:
            self.train(was)


def posed_body(body: Any, theta: Tensor, bone_lengths: Tensor, center: str = "centroid",
               mm_to_unit: float = 1.0 / 180.0) -> Dict[str, Tensor]:
    """``vertices`` (B,V,3) and ``keypoints`` (B,22,3) of Ψ_l = (θ (B,J,3), bone lengths (B,NB)) in the
    canonical scene frame: Ψ_g reset, centred as the dense-view scene source centres (``center``),
    in scene units. Differentiable."""
    from ..body.base import PoseParams

    B = theta.shape[0]
    z = torch.zeros(B, 3, dtype=theta.dtype, device=theta.device)
    params = PoseParams(theta=theta, bone_lengths=bone_lengths, rotation=z, translation=z,
                        scale=torch.ones(B, 1, dtype=theta.dtype, device=theta.device))
    out = body(params)
    verts, kp = out.vertices, out.keypoints
    if center == "centroid":
        c = verts.mean(1, keepdim=True)
    elif center == "origin":
        c = torch.zeros_like(verts[:, :1])
    else:
        raise InputError(f"center must be centroid or origin, got {center!r}")
    return {"vertices": (verts - c) * mm_to_unit, "keypoints": (kp - c) * mm_to_unit}


__all__ = ["PoseEstimator", "PoseEstimate", "posed_body"]
