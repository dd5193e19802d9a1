"""One photo's pose estimate: preprocess as the estimator was trained, estimate, pose the body."""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

from ..data.preprocess import preprocess_input
from .checkpoint import LoadedEstimator
from .estimator import posed_body


@dataclass
class FramePose:
    """The estimate for one image, canonical scene frame (scene units): ``R`` (3,3) the input
    camera's viewpoint (world-to-camera), ``theta`` (J,3), ``bone_lengths`` (NB,), ``keypoints``
    (22,3), ``vertices`` (V,3) of the posed body, ``faces`` (F,3), ``direction_confidence`` the
    probability mass of the chosen direction bin's 30° window (low = ambiguous view)."""

    R: Tensor
    theta: Tensor
    bone_lengths: Tensor
    keypoints: Tensor
    vertices: Tensor
    faces: Tensor
    direction_confidence: float


@torch.no_grad()
def estimate_pose(est: LoadedEstimator, rgb: Tensor, mask: Tensor, background=1.0) -> FramePose:
    """``rgb`` (H,W,3) in [0,1] of the photo (any size) and its ``mask`` (H,W,1) -> :class:`FramePose`.
    The photo is composited over ``background`` with the mask and preprocessed (centroid centred,
    extent scaled) exactly like the estimator's training inputs."""
    S = est.input_size
    img, m, _ = preprocess_input(rgb.float(), mask.float(), fraction=est.input_fraction, out_size=(S, S),
                                 background=background, apply_mask=True)
    p = est.net.estimate(img[None], m[None])
    pb = posed_body(est.body, p.theta, p.bone_lengths, est.center, est.mm_to_unit)
    bins = est.net.bins
    top = bins[p.direction_probs[0].argmax()]
    conf = float(p.direction_probs[0][(bins @ top) >= 0.866].sum())
    return FramePose(R=p.R[0].cpu(), theta=p.theta[0].cpu(), bone_lengths=p.bone_lengths[0].cpu(),
                     keypoints=pb["keypoints"][0].cpu(), vertices=pb["vertices"][0].cpu(),
                     faces=est.body.faces.detach().long().cpu(), direction_confidence=conf)


__all__ = ["FramePose", "estimate_pose"]
