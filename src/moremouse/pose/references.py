"""Reference estimates of viewpoint and pose scored beside the estimator (issue #20).

``retrieval``: the training-bank input whose preprocessed mask has the highest IoU with the input's
(both are centred and scaled alike by the preprocessing), taken with its viewpoint, θ and
keypoints: what a nearest-neighbour lookup over the same training renders knows. Ties go to the
lowest bank index.
"""

from __future__ import annotations

from typing import Dict

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor

from ..cameras.rigs import look_at


class BankRetrieval:
    """Nearest bank input by mask IoU at ``size``² (area-resized, binarised at 0.5)."""

    def __init__(self, bank: Dict[str, np.ndarray], size: int = 32) -> None:
        self.size = int(size)
        m = torch.from_numpy(bank["mask"]).float().unsqueeze(1) / 255.0
        self.masks = (F.interpolate(m, size=(self.size, self.size), mode="area")[:, 0] > 0.5).reshape(len(m), -1)
        self.area = self.masks.sum(-1).float()
        self.R, _ = look_at(torch.from_numpy(bank["direction"]).float())
        vf = torch.from_numpy(bank["view_frame"]).long()
        self.keypoints = torch.from_numpy(bank["keypoints"])[vf]
        self.theta = torch.from_numpy(bank["theta"])[vf]
        self.bone_lengths = torch.from_numpy(bank["bone_lengths"])[vf]

    @torch.no_grad()
    def match(self, mask: Tensor) -> Tensor:
        """(B,) bank indices of the best matches of masks (B,S,S,1) in [0,1]."""
        q = F.interpolate(mask.permute(0, 3, 1, 2).float(), size=(self.size, self.size), mode="area")[:, 0] > 0.5
        q = q.reshape(len(q), -1).float()
        inter = q @ self.masks.float().t()
        union = q.sum(-1, keepdim=True) + self.area[None] - inter
        iou = inter / union.clamp_min(1)
        return iou.argmax(-1)          # first maximum = lowest index

    def estimate(self, mask: Tensor) -> Dict[str, Tensor]:
        """``R`` (B,3,3), ``keypoints`` (B,22,3) canonical scene units, ``theta``, ``bone_lengths``."""
        i = self.match(mask)
        return {"index": i, "R": self.R[i], "keypoints": self.keypoints[i], "theta": self.theta[i],
                "bone_lengths": self.bone_lengths[i]}


__all__ = ["BankRetrieval"]
