"""Shared Hydra plumbing for the console scripts."""

from __future__ import annotations

import logging
import os
import sys
from pathlib import Path
from typing import Any, Callable, List, Optional, Sequence, Tuple

import hydra
from omegaconf import DictConfig, OmegaConf

from ..configs import register_resolvers
from ..utils.paths import atomic_path

#: The config tree ships inside the package, so mains work after a non-editable install from any cwd.
CONFIG_PATH = "pkg://moremouse.configs"

#: Exit status of a user error (bad config, bad input file, occupied output folder).
USER_ERROR_EXIT = 2
#: Exit status after Ctrl-C (128 + SIGINT, as shells report it).
INTERRUPT_EXIT = 130

log = logging.getLogger("moremouse")

register_resolvers()  # before Hydra composes: hydra/default.yaml names the run folder with them

#: dotted names of the project's own Hydra callbacks, the only ones ``hydra.callbacks`` may name
#: (the project ships none: every ``hydra.callbacks`` entry is refused)
HYDRA_CALLBACKS: Tuple[str, ...] = ()
#: modules whose classes ``hydra.launcher`` / ``hydra.sweeper`` may name (Hydra's own plug-in rule)
HYDRA_PLUGIN_MODULES = ("hydra._internal.core_plugins.", "hydra_plugins.")


def hydra_node_problem(node: Any, allowed_callbacks: Sequence[str] = HYDRA_CALLBACKS) -> Optional[str]:
    """Why the ``hydra`` node of a composed config may not run (None when it may). Hydra instantiates
    ``_target_`` s under ``hydra.callbacks`` (any callable: ``builtins.open`` truncates a file) and
    passes the logging nodes to ``logging.config.dictConfig`` (whose ``()`` and handler ``class``
    keys call any callable), before a command could look at its config; a shared config file can
    set them as well as the command line. Allowed: the callbacks in ``allowed_callbacks``, Hydra's
    launcher / sweeper plug-ins, and ``logging.*`` classes in the logging nodes."""
    tree = OmegaConf.to_container(node, resolve=False) if OmegaConf.is_config(node) else node

    def target_of(value: Any, key: str) -> str:
        if isinstance(value, str) and "${" in value and OmegaConf.is_config(node):
            try:
                return str(OmegaConf.select(node, key, throw_on_resolution_failure=True))
            except Exception:
                return value
        return str(value)

    def walk(n: Any, path: List[str]) -> Optional[str]:
        if isinstance(n, dict):
            for k, v in n.items():
                here = path + [str(k)]
                key = ".".join(here)
                if k == "_target_":
                    target = target_of(v, key)
                    top = path[0] if path else ""
                    if top in ("launcher", "sweeper") and len(path) == 1:
                        if not target.startswith(HYDRA_PLUGIN_MODULES):
                            return f"hydra.{key}={target} is not a Hydra launcher / sweeper plug-in"
                    elif not (top == "callbacks" and len(path) == 2 and target in allowed_callbacks):
                        return (f"hydra.{key}={target}: a _target_ under hydra. names code to run; "
                                + ("only the project's own Hydra callbacks may be named here"
                                   if top == "callbacks" else "it is not allowed here")
                                + (f" ({', '.join(allowed_callbacks)})" if allowed_callbacks and top == "callbacks"
                                   else ""))
                elif k == "()" and path and path[0].endswith("_logging"):
                    return f"hydra.{key}={v}: a logging factory ('()') names code to run; it is not allowed"
                elif (k == "class" and path and path[0].endswith("_logging")
                      and not target_of(v, key).startswith("logging.")):
                    return f"hydra.{key}={v}: logging classes must be logging.* classes"
                found = walk(v, here)
                if found:
                    return found
        elif isinstance(n, list):
            for i, v in enumerate(n):
                found = walk(v, path + [str(i)])
                if found:
                    return found
        return None

    return walk(tree, [])


#: set while a console script's Hydra main runs: config refusals then end the process in one line
_IN_MAIN = {"active": False}


def _refuse(exc: BaseException) -> None:
    """Inside a console script: one ``error:`` line and exit status 2 (``HYDRA_FULL_ERROR=1``:
    raise). Elsewhere (``hydra.compose`` in a program or a test): raise."""
    if not _IN_MAIN["active"] or os.environ.get("HYDRA_FULL_ERROR") == "1":
        raise exc
    from ..errors import one_line

    print(f"error: {one_line(exc)}", file=sys.stderr)  # logging is not configured yet: no job log is touched
    sys.exit(USER_ERROR_EXIT)


def check_composed(cfg: DictConfig, run_mode: Any = None) -> None:
    """What every composed config must pass before Hydra acts on it: its ``hydra`` node names no
    code (:func:`hydra_node_problem`) and, in a console script, the run (or sweep) folder Hydra is
    about to create is writable (:func:`moremouse.utils.output_folders.writable_folder`)."""
    from ..errors import ConfigError

    hydra_node = cfg.get("hydra") if isinstance(cfg, DictConfig) else None
    if hydra_node is None:
        return
    problem = hydra_node_problem(hydra_node)
    if problem:
        _refuse(ConfigError(problem))
    if not _IN_MAIN["active"]:
        return
    from hydra.types import RunMode

    from ..errors import MoReMouseError
    from ..utils.output_folders import writable_folder

    key = "sweep.dir" if run_mode == RunMode.MULTIRUN else "run.dir"
    try:
        folder = OmegaConf.select(hydra_node, key, throw_on_resolution_failure=True)
    except Exception:  # resolved (and reported) by Hydra itself
        return
    if folder:
        try:
            writable_folder(folder, f"hydra.{key}")
        except MoReMouseError as exc:
            _refuse(exc)


def _guard_composition() -> None:
    """Route every config Hydra composes (the run's, each sweep job's) through :func:`check_composed`
    before Hydra instantiates its callbacks, configures its logging or creates the run folder: the
    one place where all of them pass (``ConfigLoaderImpl.load_configuration``)."""
    from hydra._internal.config_loader_impl import ConfigLoaderImpl

    original = ConfigLoaderImpl.load_configuration
    if getattr(original, "_moremouse_guard", False):
        return

    def load_configuration(self, config_name, overrides, run_mode, *args, **kwargs):
        cfg = original(self, config_name, overrides, run_mode, *args, **kwargs)
        check_composed(cfg, run_mode)
        return cfg

    load_configuration._moremouse_guard = True  # type: ignore[attr-defined]
    ConfigLoaderImpl.load_configuration = load_configuration  # type: ignore[method-assign]


_guard_composition()


def write_hydra_snapshot(cfg: DictConfig, target: Path) -> Path:
    """What Hydra writes into ``<run dir>/.hydra`` (config.yaml, hydra.yaml, overrides.yaml), written
    by us because ``hydra.output_subdir`` is null: Hydra would otherwise write it before a command
    could refuse a folder that belongs to another run."""
    from hydra.core.hydra_config import HydraConfig

    hc = HydraConfig.get()
    nodes = {"config.yaml": cfg, "hydra.yaml": OmegaConf.create({"hydra": OmegaConf.to_container(hc)}),
             "overrides.yaml": OmegaConf.create(OmegaConf.to_container(hc.overrides.task))}
    for name, node in nodes.items():
        with atomic_path(Path(target) / name) as tmp:
            OmegaConf.save(node, tmp, resolve=False)
    return Path(target)


def _snapshot_default(cfg: DictConfig) -> None:
    """``.hydra/`` of a command that owns a fresh Hydra run folder (never over an existing one)."""
    from hydra.core.hydra_config import HydraConfig

    out = Path(HydraConfig.get().runtime.output_dir)
    if (out / ".hydra").exists():
        log.info("%s already has a .hydra/ snapshot; not rewritten", out)
        return
    write_hydra_snapshot(cfg, out / ".hydra")


def resolve_ckpt(cfg: DictConfig, required: bool = True, hint: str = "a moremouse-train checkpoint, e.g. "
                 "RUN/checkpoints/last.ckpt"):
    """``ckpt_path`` (the checkpoint key of every command), or its deprecated alias ``ckpt`` (a warning
    on stderr; the two must agree when both are given). None when neither is set and not ``required``."""
    from ..errors import ConfigError

    path, alias = cfg.get("ckpt_path"), cfg.get("ckpt")
    if path and alias and str(path) != str(alias):
        raise ConfigError(f"ckpt={alias} and ckpt_path={path} disagree: give ckpt_path only (ckpt is its "
                          "deprecated alias)")
    if alias and not path:
        msg = f"ckpt= is deprecated, use ckpt_path={alias}"
        log.warning(msg)
        print(f"warning: {msg}", file=sys.stderr)
    if not (path or alias):
        if required:
            raise ConfigError(f"give ckpt_path=PATH ({hint})")
        return None
    return str(path or alias)


def report_user_error(exc: BaseException) -> None:
    """One line on stderr, the same line in the job log; a refused output folder
    (:class:`~moremouse.errors.RunDirError`) on stderr only, since the job log may lie in the very
    folder that was refused (``moremouse-train`` into a trained run)."""
    from ..errors import RunDirError, one_line

    line = one_line(exc)
    if not isinstance(exc, RunDirError):
        log.error("%s: %s", type(exc).__name__, line)
    print(f"error: {line}", file=sys.stderr)


def hydra_entry(config_name: str,
                snapshot: bool = True) -> Callable[[Callable[[DictConfig], object]], Callable[[], None]]:
    """Wrap ``fn(cfg)`` as a console-script main for ``configs/<config_name>.yaml``.

    A user error (:class:`moremouse.errors.MoReMouseError`, which includes unknown registry keys)
    ends in one ``error: ...`` line on stderr and exit status 2; Ctrl-C in ``error: interrupted``
    and status 130. Any other exception is a bug and keeps its traceback. ``HYDRA_FULL_ERROR=1``
    re-raises user errors too. ``snapshot=False``: the command writes ``.hydra/`` itself, after
    its own checks (``moremouse-train``, which may run in an existing run folder).
    """

    def deco(fn: Callable[[DictConfig], object]) -> Callable[[], None]:
        @hydra.main(version_base="1.3", config_path=CONFIG_PATH, config_name=config_name)
        def _main(cfg: DictConfig) -> None:
            from ..errors import MoReMouseError

            from ..utils.config_checks import check_resolvable

            full = os.environ.get("HYDRA_FULL_ERROR") == "1"
            try:
                check_resolvable(cfg)  # ~model and the like: one line naming the key, before any work
                if snapshot:
                    _snapshot_default(cfg)
                fn(cfg)
            except MoReMouseError as exc:
                if full:
                    raise
                report_user_error(exc)
                sys.exit(USER_ERROR_EXIT)
            except KeyboardInterrupt:
                if full:
                    raise
                log.error("interrupted (KeyboardInterrupt)")
                print("error: interrupted (Ctrl-C)", file=sys.stderr)
                sys.exit(INTERRUPT_EXIT)

        def main() -> None:
            _guard_composition()
            _IN_MAIN["active"] = True
            try:
                _main()
            finally:
                _IN_MAIN["active"] = False

        main.__doc__ = fn.__doc__
        return main

    return deco
