"""Build the compared methods from ``{label: {name: <baseline key>, ...args}}`` specs."""

from __future__ import annotations

import inspect
from typing import Any, Dict, Mapping

from ..errors import ConfigError
from ..utils.config import plain_dict


def scene_context(body: Any, pose_prior: Any, generation: Any, data_root: Any = None) -> Dict[str, Any]:
    """What the scene-rendering references (template, mean_target, retrieval) take from the dataset's
    config: ``body``, ``pose_prior``, ``generation`` and, from it, the scene ``source`` and
    ``renderer``; with ``data_root`` (the evaluated dataset's folder) also ``data_root``, for the
    references that read its ground truth (retrieval_oracle)."""
    gen = plain_dict(generation)
    ctx = {"body": plain_dict(body), "pose_prior": plain_dict(pose_prior), "generation": gen,
           "source": dict(gen.get("source") or {"name": "mesh_body"}),
           "renderer": dict(gen.get("renderer") or {"name": "mesh"})}
    if data_root is not None:
        ctx["data_root"] = str(data_root)
    return ctx


def build_methods(specs: Mapping[str, Any], context: Mapping[str, Any]) -> Dict[str, Any]:
    """{label: {name: <baseline key>, ...args}} -> {label: ReconstructionMethod}.

    A baseline whose constructor takes a ``context`` key (see :func:`scene_context`) that its spec
    does not set gets the context's value."""
    from ..registry import REGISTRY, build_from_cfg

    methods = {}
    for label, spec in specs.items():
        spec = dict(spec or {})
        if "name" not in spec:
            raise ConfigError(f"method {label!r} needs a 'name' (baseline key; known: {', '.join(REGISTRY.keys('baseline'))})")
        params = inspect.signature(REGISTRY.find("baseline", spec["name"])).parameters
        extra = {k: v for k, v in context.items() if k in params and k not in spec}
        methods[label] = build_from_cfg("baseline", spec, **extra)
    return methods


__all__ = ["scene_context", "build_methods"]
