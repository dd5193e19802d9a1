"""Compared reconstruction methods (registry kind ``baseline``). Plug-ins add more."""

from .base import ReconstructionMethod
from .builder import build_methods, scene_context
from .external import ExternalRenders
from .mean_target import MeanTargetBaseline
from .moremouse_method import MoReMouseMethod, load_network
from .posed_body import PosedBodyMethod
from .retrieval import RetrievalBaseline, RetrievalOracle
from .silhouette_fit import SilhouetteFitBaseline
from .template import TemplateBaseline

__all__ = ["ReconstructionMethod", "MoReMouseMethod", "TemplateBaseline", "MeanTargetBaseline", "load_network",
           "build_methods", "scene_context", "SilhouetteFitBaseline", "ExternalRenders", "RetrievalBaseline",
           "RetrievalOracle", "PosedBodyMethod"]
