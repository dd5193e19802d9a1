"""Component registry: one namespace per component kind, short keys, plug-ins via entry points.

Built-in components register themselves when their sub-package is imported; ``find`` imports the
built-in sub-packages and the ``moremouse.plugins`` entry points on first use, so configs can name
any component by key without importing code. Each kind has an interface (:mod:`moremouse.contracts`),
checked when a component registers; a plug-in with a component that breaks it is refused whole.
A component's options are its constructor's keyword arguments: ``build`` refuses any other. Components whose module pulls in Lightning (seconds of
import time) are listed in ``DEFERRED_BUILTINS`` and imported only when that key is looked up or the
kind is listed.

Example::

    @register("body", "procedural")
    class ProceduralMouse(BodyModel): ...

    body = build("body", "procedural", num_vertices=8000)
"""

from __future__ import annotations

import importlib
import logging
from dataclasses import dataclass
from typing import Any, Callable, Dict, List, Optional

from .contracts import check_contract
from .errors import ConfigError, MoReMouseError

log = logging.getLogger(__name__)

#: Every kind of swappable component. A key is unique within its kind.
KINDS = (
    "body",  # articulated body models (mammal, procedural, google)
    "pose_prior",  # pose sequence generators
    "rig",  # camera rigs (sphere, eval4, dannce)
    "renderer",  # mesh renderers: (vertices, faces, cameras, ...) -> images (mesh, gaussians)
    "splatter",  # Gaussian splatting: (means, quats, scales, opacities, colors, cameras) -> images
    "scene_source",  # what the dense-view dataset renders (mesh body)
    "dataset",  # datasets / data modules
    "encoder",  # image encoders (dinov2, vit_tiny)
    "triplane_decoder",  # image tokens -> triplane
    "field",  # triplane -> density / features (multi-head MLP)
    "volume_renderer",  # NeRF / DMTet
    "loss",  # reconstruction loss terms
    "embedding_loss",  # geodesic embedding objectives
    "baseline",  # reconstruction methods compared in evaluation
    "segmenter",  # foreground masks of input photos / videos (moremouse-reconstruct)
    "system",  # LightningModules
    "pose_estimator",  # one image -> viewpoint, Ψ_l, keypoints (moremouse.pose)
)

#: Sub-packages whose import registers the built-in components.
BUILTIN_PACKAGES = (
    "moremouse.body",
    "moremouse.cameras",
    "moremouse.render",
    "moremouse.embedding",
    "moremouse.capture",
    "moremouse.data",
    "moremouse.models",
    "moremouse.losses",
    "moremouse.metrics",
    "moremouse.baselines",
    "moremouse.reconstruct",
    "moremouse.pose",
)

#: (kind, key) -> module that registers it; imported on first lookup instead of by ``load`` because
#: the module imports Lightning, which dominates start-up time of every CLI and first ``build``.
DEFERRED_BUILTINS = {
    ("dataset", "dense_view_datamodule"): "moremouse.data.datamodule",
    ("system", "moremouse"): "moremouse.systems",
    ("system", "agam"): "moremouse.avatar.system",
    ("scene_source", "agam"): "moremouse.avatar.source",
}

ENTRY_POINT_GROUP = "moremouse.plugins"


class RegistryError(MoReMouseError, KeyError):
    """Unknown kind, unknown key or duplicate key (a user error: one line from the CLIs)."""

    def __str__(self) -> str:  # KeyError quotes its message; keep it readable
        return str(self.args[0]) if self.args else ""


@dataclass
class Entry:
    name: str
    obj: Any
    origin: str  # "builtin" or the distribution name of the plug-in


@dataclass
class PluginFailure:
    name: str
    error: str


class Registry:
    def __init__(self) -> None:
        self._entries: Dict[str, Dict[str, Entry]] = {k: {} for k in KINDS}
        self._origin_stack: List[str] = []
        self._loaded = False
        self._loading = False
        self.plugin_failures: List[PluginFailure] = []
        self._added: List[tuple] = []  # (kind, key) registered by the plug-in being loaded

    # -- registration -------------------------------------------------------------------------
    def _check_kind(self, kind: str) -> None:
        if kind not in self._entries:
            raise RegistryError(f"unknown component kind {kind!r}; kinds: {', '.join(KINDS)}")

    def add(self, kind: str, name: str, obj: Any) -> Any:
        self._check_kind(kind)
        if not name or not isinstance(name, str):
            raise RegistryError(f"component name must be a non-empty string, got {name!r}")
        table = self._entries[kind]
        origin = self._origin_stack[-1] if self._origin_stack else _origin_of(obj)
        check_contract(kind, name, obj)
        if name in table:
            old = table[name]
            if old.obj is obj:  # re-import of the same module object
                return obj
            raise RegistryError(
                f"duplicate {kind} key {name!r}: already registered by {old.origin} "
                f"({_qualname(old.obj)}), now by {origin} ({_qualname(obj)})"
            )
        table[name] = Entry(name, obj, origin)
        if self._origin_stack:
            self._added.append((kind, name))
        return obj

    def register(self, kind: str, name: str) -> Callable[[Any], Any]:
        def deco(obj: Any) -> Any:
            return self.add(kind, name, obj)

        return deco

    # -- lookup -------------------------------------------------------------------------------
    def find(self, kind: str, name: str) -> Any:
        self._check_kind(kind)
        self.load()
        table = self._entries[kind]
        if name not in table and (kind, name) in DEFERRED_BUILTINS:
            self._import_deferred([(kind, name)])
        if name not in table:
            known = ", ".join(sorted(set(table) | {k for kd, k in DEFERRED_BUILTINS if kd == kind})) or "(none)"
            raise RegistryError(f"unknown {kind} {name!r}; known {kind} keys: {known}")
        return table[name].obj

    def build(self, kind: str, name: str, **kwargs: Any) -> Any:
        """``find(kind, name)(**kwargs)``; an option the component does not take is one ConfigError line
        (its constructor's keyword arguments are its option schema, their defaults the defaults)."""
        obj = self.find(kind, name)
        unknown, known = _unknown(obj, kwargs)
        if unknown:
            raise ConfigError(f"{kind} {name!r}: unknown option{'s' if len(unknown) > 1 else ''} "
                              f"{', '.join(unknown)}; options: {', '.join(known) or '(none)'}")
        return obj(**kwargs)

    def entries(self, kind: Optional[str] = None) -> Dict[str, Dict[str, Entry]]:
        self.load()
        if kind is not None:
            self._check_kind(kind)
        self._import_deferred([kk for kk in DEFERRED_BUILTINS if kind is None or kk[0] == kind])
        if kind is not None:
            return {kind: dict(self._entries[kind])}
        return {k: dict(v) for k, v in self._entries.items()}

    def keys(self, kind: str) -> List[str]:
        return sorted(self.entries(kind)[kind])

    # -- loading ------------------------------------------------------------------------------
    def load(self) -> None:
        """Import the built-in packages and the plug-in entry points (once)."""
        if self._loaded or self._loading:
            return
        self._loading = True
        try:
            for pkg in BUILTIN_PACKAGES:
                try:
                    importlib.import_module(pkg)
                except ModuleNotFoundError as exc:
                    if exc.name != pkg:  # a real missing dependency inside the package
                        raise
            self.load_plugins()
            self._loaded = True
        finally:
            self._loading = False

    def _import_deferred(self, keys: List[tuple]) -> None:
        """Import the modules of the deferred built-ins ``keys`` that are not registered yet."""
        if self is not REGISTRY:  # built-in modules register into the process-wide registry only
            return
        for kind, name in keys:
            if name in self._entries[kind]:
                continue
            module = DEFERRED_BUILTINS[(kind, name)]
            importlib.import_module(module)
            if name not in self._entries[kind]:
                raise RegistryError(f"{module} was imported but did not register {kind} {name!r} "
                                    "(DEFERRED_BUILTINS in moremouse/registry.py is out of date)")

    def load_plugins(self) -> None:
        from importlib.metadata import entry_points

        eps = entry_points()
        group = eps.select(group=ENTRY_POINT_GROUP) if hasattr(eps, "select") else eps.get(ENTRY_POINT_GROUP, [])
        for ep in group:
            dist = getattr(getattr(ep, "dist", None), "name", None) or ep.value.split(":")[0]
            self._origin_stack.append(f"plugin:{dist}")
            self._added = []
            try:
                hook = ep.load()
                hook(self)
            except Exception as exc:  # one broken plug-in must not take the rest down
                for kind, name in self._added:  # refused as a whole: none of its components stay
                    self._entries[kind].pop(name, None)
                msg = f"{type(exc).__name__}: {exc}".splitlines()[0]
                self.plugin_failures.append(PluginFailure(ep.name, msg))
                log.warning("moremouse plugin %r (%s) failed to load: %s", ep.name, dist, msg)
            finally:
                self._origin_stack.pop()


def _unknown(obj: Any, keys: Any) -> tuple:
    """(sorted keys ``obj``'s call does not accept, its keyword parameters); nothing unknown with **kwargs."""
    import inspect

    try:
        params = inspect.signature(obj).parameters.values()
    except (TypeError, ValueError):
        return [], []
    if any(p.kind == p.VAR_KEYWORD for p in params):
        return [], []
    known = [p.name for p in params if p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY)]
    return sorted(set(keys) - set(known)), known


def unknown_options(kind: str, name: str, keys: Any) -> tuple:
    """(options in ``keys`` that component ``kind``/``name`` does not take, the options it takes)."""
    return _unknown(REGISTRY.find(kind, name), keys)


def _qualname(obj: Any) -> str:
    return f"{getattr(obj, '__module__', '?')}.{getattr(obj, '__qualname__', repr(obj))}"


def _origin_of(obj: Any) -> str:
    mod = getattr(obj, "__module__", "") or ""
    return "builtin" if mod.startswith("moremouse.") or mod == "moremouse" else f"module:{mod.split('.')[0]}"


#: The process-wide registry.
REGISTRY = Registry()
register = REGISTRY.register
find = REGISTRY.find
build = REGISTRY.build


def _target_path(node: Any, path: str = "") -> Optional[str]:
    """Dotted path of the first ``_target_`` key anywhere inside ``node`` (mappings and lists), or None."""
    if isinstance(node, dict):
        if "_target_" in node:
            return path
        items = node.items()
    elif isinstance(node, (list, tuple)):
        items = enumerate(node)
    else:
        return None
    for key, value in items:
        found = _target_path(value, f"{path}.{key}" if path else str(key))
        if found is not None:
            return found
    return None


def build_from_cfg(kind: str, cfg: Any, **extra: Any) -> Any:
    """Build a component from a config node ``{name: key, ...kwargs}``.

    Only the registry key selects code: ``_target_`` (anywhere in the node) or import paths are refused.
    """
    from .utils.config import plain_dict

    cfg = plain_dict(cfg)
    where = _target_path(cfg)
    if where is not None:
        raise RegistryError(f"{kind} config may not use _target_ (found at {where or 'its top level'}; "
                            "configs name components by registry key)")
    if "name" not in cfg:
        raise RegistryError(f"{kind} config needs a 'name' key; known: {', '.join(REGISTRY.keys(kind))}")
    name = cfg.pop("name")
    cfg.update(extra)
    return build(kind, name, **cfg)


__all__ = ["KINDS", "DEFERRED_BUILTINS", "REGISTRY", "Registry", "RegistryError", "register", "find", "build",
           "build_from_cfg", "unknown_options"]

