"""Image-space loss terms: LPIPS (AlexNet; the network comes from :mod:`moremouse.perceptual.lpips_net`) and D-SSIM.

Both compare whole images (B,H,W,3), so with ray-subset training they need patches
(``model.patch_size``), not scattered rays; ``needs_images`` tells the training system so.
"""

from __future__ import annotations

from typing import Dict, Optional

from torch import Tensor, nn

from ..registry import register
from ..perceptual.lpips_net import get_lpips
from .terms import _get


@register("loss", "lpips")
class LPIPSLoss(nn.Module):
    """mean_b LPIPS(pred rgb, target rgb), inputs scaled from [0, 1] to [-1, 1].

    The frozen network is kept out of ``state_dict`` (it is not trained and would bloat every
    checkpoint) and follows the input's device. ``status`` tells where its trunk came from.
    """

    needs_images = True

    def __init__(self, trunk: Optional[str] = None, allow_random_trunk: bool = False, key: str = "rgb") -> None:
        super().__init__()
        self.key = key
        self.__dict__["_handle"] = get_lpips(trunk, allow_random_trunk)  # bypass Module registration

    @property
    def status(self) -> str:
        return self._handle.status

    def forward(self, pred: Dict[str, Tensor], target: Dict[str, Tensor]) -> Tensor:
        p, t = _get(pred, self.key, "lpips", "pred"), _get(target, self.key, "lpips", "target")
        return self._handle.distance(p, t).mean()


@register("loss", "ssim")
class SSIMLoss(nn.Module):
    """1 - mean_b SSIM(pred rgb, target rgb) with the evaluation metric's SSIM (Gaussian window 11).

    Not in the paper's objective. SSIM compares local means, contrast and structure, so unlike the
    per-pixel terms it penalises a translucent haze where the target is flat background; it is the
    structural term that stays available when the LPIPS trunk cannot be downloaded.
    """

    needs_images = True

    def __init__(self, key: str = "rgb") -> None:
        super().__init__()
        self.key = key

    def forward(self, pred: Dict[str, Tensor], target: Dict[str, Tensor]) -> Tensor:
        from ..metrics.image import ssim  # at call time: the loss registry loads without the metrics

        p, t = _get(pred, self.key, "ssim", "pred"), _get(target, self.key, "ssim", "target")
        if p.dim() != 4 or min(p.shape[1:3]) < 11:
            raise ValueError(f"loss 'ssim' needs (B,H,W,C) images of at least 11x11 px, got {tuple(p.shape)} "
                             "(with ray-subset training set model.patch_size >= 11 instead of rays_per_view)")
        return 1.0 - ssim(p, t).mean()


__all__ = ["LPIPSLoss", "SSIMLoss"]
