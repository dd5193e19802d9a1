"""Config nodes as plain Python: one conversion for every component that takes a config."""

from __future__ import annotations

from typing import Any, Dict


def plain_dict(cfg: Any) -> Dict[str, Any]:
    """An OmegaConf ``DictConfig`` (interpolations resolved), a mapping or None -> a new plain dict."""
    from omegaconf import DictConfig, OmegaConf  # lazily: registry load does not need omegaconf

    if isinstance(cfg, DictConfig):
        return dict(OmegaConf.to_container(cfg, resolve=True))  # type: ignore[arg-type]
    return dict(cfg or {})


def dataclass_from(cls: Any, d: Any, where: str) -> Any:
    """The dataclass ``cls`` built from a config node ``d`` (None = defaults); an unknown key or a bad
    argument is one :class:`~moremouse.errors.ConfigError` line naming ``where``."""
    from dataclasses import fields

    from ..errors import ConfigError

    d = plain_dict(d)
    known = {f.name for f in fields(cls)}
    if set(d) - known:
        raise ConfigError(f"{where}: unknown keys {sorted(set(d) - known)}; known {sorted(known)}")
    try:
        return cls(**d)
    except TypeError as exc:
        raise ConfigError(f"{where}: {exc}") from None


__all__ = ["plain_dict", "dataclass_from"]
