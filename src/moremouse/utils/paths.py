"""Where things live: real assets (read-only), the user cache, atomic writes."""

from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path
from typing import Iterator, Optional

from ..errors import InputNotFoundError

ASSETS_ENV = "MOREMOUSE_ASSETS"
CACHE_ENV = "MOREMOUSE_CACHE"


def assets_dir() -> Optional[Path]:
    """The shared real-asset folder: ``$MOREMOUSE_ASSETS``, else the first ``shared/assets``
    found beside the working directory or the source tree (``../shared/assets``). None if absent."""
    env = os.environ.get(ASSETS_ENV)
    if env:
        p = Path(env).expanduser()
        return p if p.is_dir() else None
    starts = [Path.cwd(), Path(__file__).resolve()]
    for start in starts:
        for parent in [start, *start.parents]:
            cand = parent / "shared" / "assets"
            if cand.is_dir():
                return cand
    return None


def asset(rel: str) -> Path:
    """Path of an asset below :func:`assets_dir`; a clear error when it is not there."""
    root = assets_dir()
    if root is None:
        raise InputNotFoundError(
            f"real assets not found: set ${ASSETS_ENV} to the folder holding mammal_mouse/ and real/ "
            f"(looked for shared/assets above {Path.cwd()})")
    p = root / rel
    if not p.exists():
        raise InputNotFoundError(f"asset {rel!r} not found under {root}")
    return p


def cache_dir(sub: str = "") -> Path:
    """User cache (``$MOREMOUSE_CACHE`` or ``~/.cache/moremouse``); never beside an asset."""
    base = Path(os.environ.get(CACHE_ENV) or Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "moremouse")
    p = base / sub if sub else base
    p.mkdir(parents=True, exist_ok=True)
    return p


def current_umask() -> int:
    """The process umask, read without changing it where the OS allows (``/proc/self/status``);
    elsewhere set and restored at once."""
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


@contextlib.contextmanager
def atomic_path(path: os.PathLike, suffix: str = "", replace: bool = True) -> Iterator[Path]:
    """Yield a temp path in the target's folder; rename onto ``path`` only if the block succeeds,
    so a crash never leaves a half-written file under the final name. The file gets the mode a
    plain ``open()`` would give it (``0o666`` less the umask), not ``mkstemp``'s private 0600, so
    a group can share a data root. ``replace=False``: never replace an existing ``path`` (the
    complete file is hard-linked into place; FileExistsError when ``path`` appeared meanwhile,
    e.g. written by a concurrent run)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=suffix or path.suffix, dir=path.parent)
    os.close(fd)
    tmp_path = Path(tmp)
    try:
        yield tmp_path
        os.chmod(tmp_path, 0o666 & ~current_umask())
        if replace:
            os.replace(tmp_path, path)
        else:
            os.link(tmp_path, path)
    finally:
        if tmp_path.exists():
            tmp_path.unlink()
