"""LPIPS (AlexNet) perceptual loss term; the network comes from :mod:`.lpips_net`."""

from __future__ import annotations

from typing import Dict, Optional

from torch import Tensor, nn

from ..registry import register
from .lpips_net import get_lpips


@register("loss", "lpips")
class LPIPSLoss(nn.Module):
    """mean_b LPIPS(pred rgb, target rgb), inputs scaled from [0, 1] to [-1, 1].

    The frozen network is kept out of ``state_dict`` (it is not trained and would bloat every
    checkpoint) and follows the input's device. ``status`` tells where its trunk came from.
    """

    def __init__(self, trunk: Optional[str] = None, allow_random_trunk: bool = False, key: str = "rgb") -> None:
        super().__init__()
        self.key = key
        self.__dict__["_handle"] = get_lpips(trunk, allow_random_trunk)  # bypass Module registration

    @property
    def status(self) -> str:
        return self._handle.status

    def forward(self, pred: Dict[str, Tensor], target: Dict[str, Tensor]) -> Tensor:
        for side, d in (("pred", pred), ("target", target)):
            if d.get(self.key) is None:
                raise ValueError(f"loss 'lpips' needs {side}[{self.key!r}]; {side} has keys {sorted(d)}")
        return self._handle.distance(pred[self.key], target[self.key]).mean()


__all__ = ["LPIPSLoss"]
