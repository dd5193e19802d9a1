"""Compared reconstruction methods (registry kind ``baseline``). Plug-ins add more."""

from .base import ReconstructionMethod
from .moremouse_method import MoReMouseMethod, load_network
from .template import TemplateBaseline

__all__ = ["ReconstructionMethod", "MoReMouseMethod", "TemplateBaseline", "load_network"]
