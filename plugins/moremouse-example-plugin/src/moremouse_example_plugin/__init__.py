"""Example moremouse plug-in: a camera rig (``rig/ring``) and a baseline (``baseline/ellipsoid``)."""

from __future__ import annotations

from .ellipsoid import EllipsoidBaseline
from .ring import ring_rig


def register(registry) -> None:
    """Entry point of the group ``moremouse.plugins``: receives the moremouse registry."""
    registry.add("rig", "ring", ring_rig)
    registry.add("baseline", "ellipsoid", EllipsoidBaseline)
