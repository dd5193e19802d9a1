"""Shared Hydra plumbing for the console scripts."""

from __future__ import annotations

import logging
import sys
from typing import Callable

import hydra
from omegaconf import DictConfig

#: The config tree ships inside the package, so mains work after a non-editable install from any cwd.
CONFIG_PATH = "pkg://moremouse.configs"

log = logging.getLogger("moremouse")


def hydra_entry(config_name: str) -> Callable[[Callable[[DictConfig], object]], Callable[[], None]]:
    """Wrap ``fn(cfg)`` as a console-script main for ``configs/<config_name>.yaml``.

    User errors (bad input, missing files, unknown registry keys) end in one clear message and
    exit status 2 instead of a traceback; set ``HYDRA_FULL_ERROR=1`` for the full trace.
    """

    def deco(fn: Callable[[DictConfig], object]) -> Callable[[], None]:
        @hydra.main(version_base="1.3", config_path=CONFIG_PATH, config_name=config_name)
        def _main(cfg: DictConfig) -> None:
            from ..registry import RegistryError

            try:
                fn(cfg)
            except (FileNotFoundError, FileExistsError, ValueError, RegistryError, KeyboardInterrupt) as exc:
                import os

                if os.environ.get("HYDRA_FULL_ERROR") == "1":
                    raise
                log.error("%s: %s", type(exc).__name__, exc)
                print(f"error: {exc}", file=sys.stderr)
                sys.exit(2)

        def main() -> None:
            _main()

        main.__doc__ = fn.__doc__
        return main

    return deco
