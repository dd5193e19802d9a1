"""Weighted sum of registered loss terms, built from a config mapping.

Config shape (``configs/loss/*.yaml``)::

    terms:
      mse: {weight: 1.0, channels: [rgb, embedding]}
      depth: {weight: 0.2, kind: l1}
      aux_mse: {name: mse, weight: 0.1, channels: [rgb]}   # label != registry key: give `name`

Each entry's key is its label in the logged dict and, unless ``name`` is given, its registry key
(kind ``loss``); the remaining entries are constructor arguments. A weight of 0 drops the term.
"""

from __future__ import annotations

from typing import Any, Dict, List, Mapping, Optional, Tuple

from torch import Tensor, nn

from ..errors import ConfigError
from ..registry import build
from ..utils.config import plain_dict


class CompositeLoss(nn.Module):
    """L = Σ_k λ_k L_k(pred, target); returns (total, {label: unweighted term (detached)})."""

    def __init__(self, terms: Mapping[str, Mapping[str, Any]]) -> None:
        super().__init__()
        if not terms:
            raise ConfigError("CompositeLoss needs at least one term, e.g. {mse: {weight: 1.0}}")
        self.weights: Dict[str, float] = {}
        mods = {}
        for label, spec in terms.items():
            spec = dict(spec or {})
            if "weight" not in spec:
                raise ConfigError(f"loss term {label!r} needs a 'weight' (got keys {sorted(spec)})")
            weight = float(spec.pop("weight"))
            if weight < 0:
                raise ConfigError(f"loss term {label!r}: weight must be >= 0, got {weight}")
            if weight == 0:
                continue
            key = spec.pop("name", label)
            mods[label] = build("loss", key, **spec)
            self.weights[label] = weight
        if not mods:
            raise ConfigError("CompositeLoss: every term has weight 0")
        self.terms = nn.ModuleDict(mods)

    @classmethod
    def from_config(cls, cfg: Any) -> "CompositeLoss":
        """Accept a DictConfig / dict with a ``terms`` mapping, or the mapping itself."""
        cfg = plain_dict(cfg)
        return cls(cfg["terms"] if "terms" in cfg else cfg)

    @property
    def image_terms(self) -> List[str]:
        """Labels of the terms that compare whole images (``needs_images``: LPIPS, SSIM)."""
        return [label for label, m in self.terms.items() if getattr(m, "needs_images", False)]

    @property
    def lpips_status(self) -> Optional[str]:
        """Trunk status of the first LPIPS term, None when the objective has none."""
        for m in self.terms.values():
            if hasattr(m, "status"):
                return m.status
        return None

    def forward(self, pred: Dict[str, Tensor], target: Dict[str, Tensor]) -> Tuple[Tensor, Dict[str, Tensor]]:
        total: Optional[Tensor] = None
        logs: Dict[str, Tensor] = {}
        for label, term in self.terms.items():
            value = term(pred, target)
            logs[label] = value.detach()
            weighted = self.weights[label] * value
            total = weighted if total is None else total + weighted
        logs["total"] = total.detach()
        return total, logs


__all__ = ["CompositeLoss"]
