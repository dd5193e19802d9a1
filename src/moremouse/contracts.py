"""The interface of every registry kind, checked when a component registers.

Each kind names what a registered object must be: a subclass of the kind's base class, a class or
a callable, the methods it must have and the leading parameters of its call (``forward`` for
``nn.Module`` classes, ``__call__`` for other classes, the function itself otherwise). A component
that breaks its kind's contract is refused by :meth:`moremouse.registry.Registry.add` with one
:class:`ContractError` line; a plug-in that registers one is refused as a whole (its other
components are removed again) and listed as failed by ``moremouse-list``.
"""

from __future__ import annotations

import importlib
import inspect
import sys
from dataclasses import dataclass
from typing import Any, Optional, Tuple

from .errors import MoReMouseError


class ContractError(MoReMouseError, TypeError):
    """A component does not satisfy the interface of its registry kind."""


@dataclass(frozen=True)
class Contract:
    """``base``: "module:Class" the object must subclass (None: any); ``is_class``: the object must be a
    class (else any callable); ``methods``: attributes the object (or its instances) must have;
    ``call``: names of the first parameters of its call, in order (after ``self``)."""

    summary: str
    base: Optional[str] = None
    is_class: bool = False
    methods: Tuple[str, ...] = ()
    call: Tuple[str, ...] = ()


CONTRACTS = {
    "body": Contract("BodyModel subclass", base="moremouse.body.base:BodyModel", is_class=True),
    "pose_prior": Contract("class with sample_sequence(num_frames) -> PoseParams", is_class=True,
                           methods=("sample_sequence",)),
    "rig": Contract("callable(**options) -> Cameras"),
    "renderer": Contract("mesh renderer class: renderer(vertices, faces, cameras, **shading) -> dict",
                         is_class=True, call=("vertices", "faces", "cameras")),
    "splatter": Contract("Gaussian splatting class: splatter(means, quats, scales, opacities, colors, cameras)",
                         is_class=True, call=("means", "quats", "scales", "opacities", "colors", "cameras")),
    "scene_source": Contract("class with render_scene(frame_index, cameras) and num_frames", is_class=True,
                             methods=("render_scene", "num_frames")),
    "dataset": Contract("class (dataset or data module)", is_class=True),
    "encoder": Contract("ImageEncoder subclass", base="moremouse.models.encoders:ImageEncoder", is_class=True),
    "triplane_decoder": Contract("nn.Module class: decoder(context, ...)", base="torch.nn:Module", is_class=True,
                                 call=("context",)),
    "field": Contract("nn.Module class: field(triplanes, points, heads=None)", base="torch.nn:Module",
                      is_class=True, call=("triplanes", "points")),
    "volume_renderer": Contract("nn.Module class: renderer(field, triplanes, cameras, pixels=None, ...) -> dict",
                                base="torch.nn:Module", is_class=True, call=("field", "triplanes", "cameras")),
    "loss": Contract("nn.Module class: loss(pred, target) -> scalar", base="torch.nn:Module", is_class=True,
                     call=("pred", "target")),
    "embedding_loss": Contract("class with refine(E, G)", is_class=True, methods=("refine",)),
    "baseline": Contract("ReconstructionMethod subclass", base="moremouse.baselines.base:ReconstructionMethod",
                         is_class=True),
    "segmenter": Contract("Segmenter subclass", base="moremouse.reconstruct.segmenters:Segmenter", is_class=True),
    "pose_estimator": Contract("nn.Module class: estimator(images) -> dict, with estimate(rgb, mask)",
                               base="torch.nn:Module", is_class=True, methods=("estimate", "decode"),
                               call=("images",)),
    "system": Contract("LightningModule class", base="lightning.pytorch:LightningModule", is_class=True,
                       methods=("training_step",)),
}


def _base_class(path: str) -> type:
    module, name = path.split(":")
    mod = sys.modules.get(module)
    if mod is None or not hasattr(mod, name):  # a base module still being imported has the class already
        mod = importlib.import_module(module)
    return getattr(mod, name)


def _call_parameters(obj: Any, is_class: bool) -> Optional[list]:
    """Parameter names of the object's call (None when they cannot be read)."""
    target = obj
    if is_class:
        import torch.nn as nn

        target = obj.forward if issubclass(obj, nn.Module) else getattr(obj, "__call__", None)
    try:
        params = list(inspect.signature(target).parameters.values())
    except (TypeError, ValueError):
        return None
    if is_class and params and params[0].name == "self":
        params = params[1:]
    if any(p.kind == p.VAR_POSITIONAL for p in params):
        return None  # *args: anything goes
    return [p.name for p in params if p.kind in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD)]


def contract_problem(kind: str, obj: Any) -> Optional[str]:
    """What ``obj`` lacks to be a ``kind`` component, or None when it satisfies the contract."""
    c = CONTRACTS.get(kind)
    if c is None:
        return None
    if c.is_class and not inspect.isclass(obj):
        return f"must be a class ({c.summary}), got {type(obj).__name__}"
    if not callable(obj):
        return f"must be callable ({c.summary}), got {type(obj).__name__}"
    if c.base is not None and not issubclass(obj, _base_class(c.base)):
        return f"must subclass {c.base.replace(':', '.')} ({c.summary})"
    missing = [m for m in c.methods if not hasattr(obj, m)]
    if missing:
        return f"lacks {', '.join(missing)} ({c.summary})"
    if c.call:
        names = _call_parameters(obj, c.is_class)
        if names is not None and names[:len(c.call)] != list(c.call):
            return f"must be called as ({', '.join(c.call)}, ...), its call takes ({', '.join(names)})"
    return None


def check_contract(kind: str, name: str, obj: Any) -> None:
    """Raise :class:`ContractError` (one line) when ``obj`` breaks the contract of ``kind``."""
    problem = contract_problem(kind, obj)
    if problem is not None:
        qual = f"{getattr(obj, '__module__', '?')}.{getattr(obj, '__qualname__', type(obj).__name__)}"
        raise ContractError(f"{kind} {name!r} ({qual}) {problem}")


__all__ = ["CONTRACTS", "Contract", "ContractError", "check_contract", "contract_problem"]
