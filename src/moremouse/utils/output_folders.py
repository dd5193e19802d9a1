"""Output folders that must not be mixed or silently replaced.

Two rules, shared by the commands:

* a resumable output (a capture folder, a dense-view dataset root) records the settings it was
  made with; resuming it with other settings is refused, naming the keys that differ
  (:func:`claim_settings`, :func:`refuse_other_settings`);
* a results folder (``moremouse-eval out=DIR``) that already holds files is refused unless the
  user asks to overwrite (:func:`refuse_nonempty`).
"""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path
from typing import Any, Iterable, List, Mapping, Optional, Sequence

from ..errors import InputError, RunDirError
from .paths import current_umask


def canonical(obj: Any) -> str:
    """One JSON spelling per value (sorted keys; tuples as lists; other objects as ``str``)."""
    return json.dumps(obj, sort_keys=True, default=str)


def differing_keys(old: Mapping[str, Any], new: Mapping[str, Any], keys: Optional[Iterable[str]] = None) -> List[str]:
    """The keys (default: all of both) whose canonical JSON differs between ``old`` and ``new``."""
    keys = sorted(set(old) | set(new)) if keys is None else list(keys)
    return [k for k in keys if canonical(old.get(k)) != canonical(new.get(k))]


def read_record(path: os.PathLike, what: str) -> Any:
    """A JSON file the project wrote (settings record, manifest); :class:`InputError` naming it
    when it cannot be read or parsed."""
    try:
        return json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise InputError(f"{path}: cannot read the {what} ({type(exc).__name__}: {str(exc).splitlines()[0]})") from exc


def refuse_other_settings(root: os.PathLike, what: str, diff: Sequence[str]) -> None:
    """Raise :class:`RunDirError` when ``diff`` (differing setting keys) is not empty."""
    if diff:
        raise RunDirError(f"{root} holds a {what} made with other settings ({', '.join(diff)} differ); resume needs "
                          "the same settings — choose another output folder")


def _create_exclusive(path: Path, text: str) -> bool:
    """Write ``text`` to ``path`` unless it exists (atomic and never replacing: a complete temp file
    hard-linked into place). Returns False when another process created it first."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=path.suffix, dir=path.parent)
    try:
        with os.fdopen(fd, "w") as fh:
            fh.write(text)
        os.chmod(tmp, 0o666 & ~current_umask())
        os.link(tmp, path)
        return True
    except FileExistsError:
        return False
    finally:
        os.unlink(tmp)


def claim_settings(path: os.PathLike, settings: Mapping[str, Any], what: str, root: Optional[os.PathLike] = None,
                   legacy: Optional[Mapping[str, Any]] = None) -> None:
    """Record ``settings`` in ``path`` (JSON) or, when a record is already there (or, for folders
    made before records existed, ``legacy`` settings), refuse if any top-level key differs.
    Concurrent writers with the same settings (shard-range multiruns) all pass."""
    path = Path(path)
    root = path.parent if root is None else root
    settings = json.loads(canonical(dict(settings)))
    if not path.exists() and legacy is not None:
        refuse_other_settings(root, what, differing_keys(legacy, settings, settings.keys()))
    if not path.exists() and _create_exclusive(path, json.dumps(settings, indent=1, sort_keys=True)):
        return
    old = read_record(path, f"{what} settings record")
    if not isinstance(old, dict):
        raise RunDirError(f"{path}: not a {what} settings record; choose another output folder")
    refuse_other_settings(root, what, differing_keys(old, settings))


def refuse_nonempty(folder: os.PathLike, overwrite: bool, what: str, flag: str = "overwrite=true",
                    ignore: Iterable[str] = (".hydra",), ignore_suffixes: Iterable[str] = (".log",)) -> Path:
    """``folder``, unless it already holds files and ``overwrite`` is false (then :class:`RunDirError`
    naming a few of them). Hydra's own files (``ignore``, top-level ``*.log``) do not count."""
    folder = Path(folder)
    if overwrite or not folder.is_dir():
        return folder
    skip, suffixes = set(ignore), tuple(ignore_suffixes)
    found = sorted(p.name for p in folder.iterdir() if p.name not in skip and not p.name.endswith(suffixes))
    if found:
        shown = ", ".join(found[:4]) + (", ..." if len(found) > 4 else "")
        raise RunDirError(f"{what} folder {folder} is not empty ({shown}); writing there would replace its files: "
                          f"choose an empty folder, or pass {flag}")
    return folder


__all__ = ["canonical", "claim_settings", "differing_keys", "read_record", "refuse_nonempty", "refuse_other_settings"]
