"""Config nodes as plain Python: one conversion for every component that takes a config."""

from __future__ import annotations

from typing import Any, Dict


def plain_dict(cfg: Any) -> Dict[str, Any]:
    """An OmegaConf ``DictConfig`` (interpolations resolved), a mapping or None -> a new plain dict."""
    from omegaconf import DictConfig, OmegaConf  # lazily: registry load does not need omegaconf

    if isinstance(cfg, DictConfig):
        return dict(OmegaConf.to_container(cfg, resolve=True))  # type: ignore[arg-type]
    return dict(cfg or {})


__all__ = ["plain_dict"]
