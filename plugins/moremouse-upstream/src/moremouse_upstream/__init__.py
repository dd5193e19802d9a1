"""moremouse plug-in: the paper's upstream methods as ``baseline`` components, each with its status.

``register`` (entry point ``moremouse.plugins``) adds ``triposr_official``, ``triplane_gs_official``,
``lgm``, ``instantmesh``, ``fauna3d`` and ``trellis``. Importing this package imports no upstream
code; :func:`status` says per method ``available`` or ``missing: <what>``.
"""

from __future__ import annotations

from typing import Dict

from .availability import UpstreamUnavailableError
from .methods import METHODS


def register(registry) -> None:
    """Entry point of the group ``moremouse.plugins``: receives the moremouse registry."""
    for key, cls in METHODS.items():
        registry.add("baseline", key, cls)


def status() -> Dict[str, str]:
    """{key: "available" | "missing: <what>"} with default options (nothing is imported or loaded)."""
    return {key: cls.status() for key, cls in METHODS.items()}


__all__ = ["register", "status", "METHODS", "UpstreamUnavailableError"]
