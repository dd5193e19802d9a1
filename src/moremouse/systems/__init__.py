"""LightningModules (kind ``system``) and their training plumbing (optimiser, targets, RNG, trainer)."""

from .moremouse_system import MoReMouseSystem, validation_grid

__all__ = ["MoReMouseSystem", "validation_grid"]
