"""What an upstream method needs (packages, weight files, CUDA) and one line saying what is missing.

Nothing here imports an upstream package: packages are looked up with ``importlib.util.find_spec``
(a dotted name imports its parent package only), files by path, CUDA through torch. The checks
run in the order package → weights → CUDA, and every missing item goes into one message.
"""

from __future__ import annotations

import glob
import importlib.util
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable, List, Optional, Sequence

from moremouse.errors import MoReMouseError

#: Environment variable naming the folder where the adapters look for upstream weights and
#: repository clones by default (``$MOREMOUSE_UPSTREAM_DIR/<method>/...``).
UPSTREAM_DIR_ENV = "MOREMOUSE_UPSTREAM_DIR"


class UpstreamUnavailableError(MoReMouseError, RuntimeError):
    """An upstream method cannot run here: a package, a weight file or CUDA is missing (one line)."""


@dataclass(frozen=True)
class Package:
    """An importable module the method needs and how to get it."""

    module: str
    install: str


@dataclass(frozen=True)
class Weights:
    """A weight file (or folder) the method needs: the option that names it, where it is looked for
    when the option is not set, and how to get it."""

    option: str
    what: str
    download: str
    kind: str = "weights"  # or "repository" (an upstream clone the adapter imports from), "config"


def importable(module: str) -> bool:
    """Whether ``module`` can be imported (without importing it; a dotted name imports its parent)."""
    try:
        return importlib.util.find_spec(module) is not None
    except (ImportError, ValueError, AttributeError):
        return False


def cuda_available() -> bool:
    import torch

    return bool(torch.cuda.is_available())


def upstream_dir(method: str) -> Path:
    """Default folder of a method's files: ``$MOREMOUSE_UPSTREAM_DIR/<method>`` (or
    ``~/.cache/moremouse/upstream/<method>`` when the variable is unset)."""
    root = os.environ.get(UPSTREAM_DIR_ENV)
    base = Path(root).expanduser() if root else Path.home() / ".cache" / "moremouse" / "upstream"
    return base / method


def hf_snapshot(repo_id: str, filename: str) -> Optional[Path]:
    """``filename`` in a Hugging Face hub cache snapshot of ``repo_id`` (what ``hf_hub_download``
    fetched before), or None. Looks in ``$HF_HUB_CACHE`` / ``$HF_HOME/hub`` / ``~/.cache/huggingface/hub``."""
    roots = [os.environ.get("HF_HUB_CACHE"), os.path.join(os.environ["HF_HOME"], "hub") if os.environ.get("HF_HOME")
             else None, str(Path.home() / ".cache" / "huggingface" / "hub")]
    folder = "models--" + repo_id.replace("/", "--")
    for root in filter(None, roots):
        hits = sorted(glob.glob(os.path.join(root, folder, "snapshots", "*", filename)))
        if hits:
            return Path(hits[-1])
    return None


def first_existing(paths: Iterable[Optional[os.PathLike]]) -> Optional[Path]:
    for p in paths:
        if p is not None and Path(p).expanduser().exists():
            return Path(p).expanduser()
    return None


def missing_items(packages: Sequence[Package], weights: Sequence[tuple], needs_cuda: bool) -> List[str]:
    """Missing requirements in check order, each as ``"<kind> <name> (<how to get it>)"``.

    ``weights``: (Weights, resolved path or None, the places searched) triples."""
    by_hint: dict = {}
    for p in packages:
        if not importable(p.module):
            by_hint.setdefault(p.install, []).append(p.module)
    out = [f"package{'s' if len(m) > 1 else ''} {', '.join(m)} ({hint})" for hint, m in by_hint.items()]
    for w, path, searched in weights:
        if path is None:
            out.append(f"{w.kind} {w.what} (set {w.option}=PATH or put it at {searched}; {w.download})")
    if needs_cuda and not cuda_available():
        out.append("CUDA (the upstream code runs on an NVIDIA GPU only)")
    return out


def short_status(items: Sequence[str]) -> str:
    """``available`` or ``missing: a, b, c`` with only the names (what the listing prints)."""
    if not items:
        return "available"
    return "missing: " + ", ".join(i.split(" (")[0] for i in items)


def raise_if_missing(key: str, items: Sequence[str]) -> None:
    """One :class:`UpstreamUnavailableError` line naming everything missing, or nothing."""
    if items:
        raise UpstreamUnavailableError(f"baseline {key!r} cannot run here: missing " + "; ".join(items))


__all__ = ["UPSTREAM_DIR_ENV", "UpstreamUnavailableError", "Package", "Weights", "importable", "cuda_available",
           "upstream_dir", "hf_snapshot", "first_existing", "missing_items", "short_status", "raise_if_missing"]
