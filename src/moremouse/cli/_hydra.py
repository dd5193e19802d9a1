"""Shared Hydra plumbing for the console scripts."""

from __future__ import annotations

import logging
import os
import sys
from pathlib import Path
from typing import Callable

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
    """One line on stderr, the same line in the job log."""
    from ..errors import one_line

    line = one_line(exc)
    log.error("%s: %s", type(exc).__name__, line)
    print(f"error: {line}", file=sys.stderr)


def hydra_entry(config_name: str, snapshot: bool = True) -> Callable[[Callable[[DictConfig], object]], Callable[[], None]]:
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

            full = os.environ.get("HYDRA_FULL_ERROR") == "1"
            try:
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
            _main()

        main.__doc__ = fn.__doc__
        return main

    return deco
