"""The Hydra config tree (``pkg://moremouse.configs``). Importing it registers the OmegaConf
resolvers the configs use, so composing works from the CLIs and from ``hydra.compose`` alike."""

from __future__ import annotations

import os


def _run_tag() -> str:
    """Suffix of the default run-folder names: the process id. The timestamp before it has
    one-second resolution; two processes alive at the same time never share a pid, so concurrent
    runs on one machine get different folders (across machines the run-folder lock refuses)."""
    return f"pid{os.getpid()}"


def register_resolvers() -> None:
    """``${moremouse.run_tag:}`` (cached, so one process resolves it to one value)."""
    from omegaconf import OmegaConf

    if not OmegaConf.has_resolver("moremouse.run_tag"):
        OmegaConf.register_new_resolver("moremouse.run_tag", _run_tag, use_cache=True)


register_resolvers()
