"""Output folders that must not be mixed or silently replaced.

Rules shared by the commands:

* every output path is checked before any work: a folder must be creatable and writable, a file
  must not be a folder and its folder must be writable (:func:`writable_folder`,
  :func:`writable_file`); an existing output file is refused unless the user asks to overwrite;
* one command at a time writes an output folder: :class:`FolderLock` (``flock`` on
  ``<folder>/.lock``, dropped by the OS when the holder exits or is killed);
* a resumable output (a capture folder, a dense-view dataset root) records the settings it was
  made with; resuming it with other settings is refused, naming the keys that differ
  (:func:`claim_settings`, :func:`refuse_other_settings`);
* a results folder (``moremouse-eval out=DIR``) that already holds files is refused unless the
  user asks to overwrite (:func:`refuse_nonempty`).
"""

from __future__ import annotations

import json
import logging
import os
import socket
import tempfile
import time
from pathlib import Path
from typing import Any, Iterable, List, Mapping, Optional, Sequence

from ..errors import InputError, RunDirError
from .paths import current_umask

log = logging.getLogger("moremouse")

#: the lock file every command holds in the output folder it writes
LOCK_NAME = ".lock"


def _probe_write(folder: Path) -> Optional[str]:
    """None when a file can be created in the existing folder ``folder``, else why not (a real
    create-and-remove: permission bits say nothing for root, read-only mounts or quotas)."""
    try:
        fd, probe = tempfile.mkstemp(prefix=".write_probe.", dir=folder)
    except OSError as exc:
        return exc.strerror or type(exc).__name__
    os.close(fd)
    os.unlink(probe)
    return None


def writable_folder(folder: os.PathLike, what: str, create: bool = False) -> Path:
    """``folder`` (``~`` expanded) when files can be written in it: it is a folder, or does not
    exist yet and every existing folder above it lets it be created. Otherwise :class:`RunDirError`
    ``<what> <folder> is not writable (<why>)``. Nothing is created unless ``create``."""
    folder = Path(folder).expanduser()
    if folder.exists() and not folder.is_dir():
        raise RunDirError(f"{what} {folder} is not writable (it is a file, not a folder)")
    existing = folder
    while not existing.exists():
        if existing.parent == existing:
            break
        existing = existing.parent
    if existing != folder and not existing.is_dir():
        raise RunDirError(f"{what} {folder} is not writable ({existing} is a file, not a folder)")
    why = _probe_write(existing)
    if why is not None:
        raise RunDirError(f"{what} {folder} is not writable ({why} in {existing})")
    if create:
        try:
            folder.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise RunDirError(f"{what} {folder} is not writable ({exc.strerror or exc})") from None
    return folder


def writable_file(path: os.PathLike, what: str, overwrite: bool = True, flag: str = "overwrite=true") -> Path:
    """``path`` (``~`` expanded) when it can be written: not a folder, its folder writable
    (:func:`writable_folder`) and, unless ``overwrite``, not there yet. Nothing is created."""
    path = Path(path).expanduser()
    if path.is_dir():
        raise RunDirError(f"{what} {path} is a folder; give a file name")
    writable_folder(path.parent, f"the folder of {what}")
    if path.exists() and not overwrite:
        raise RunDirError(f"{what} {path} already exists; writing it would replace it: choose another name, "
                          f"or pass {flag}")
    return path


class FolderLock:
    """Exclusive ``flock`` on ``<folder>/.lock`` for as long as this object is open: one command at
    a time writes ``folder``. The OS drops the lock when the holder exits or is killed, so a crash
    never leaves a stale lock. A second holder is refused with one :class:`RunDirError` naming the
    process that holds the folder; ``command`` and ``hint`` finish that line."""

    def __init__(self, folder: os.PathLike, command: str = "moremouse command", what: str = "output folder",
                 hint: str = "wait for it to finish, or choose another folder") -> None:
        self.folder = Path(folder)
        self.path = self.folder / LOCK_NAME
        self.command, self.what, self.hint = command, what, hint
        self._fh = None

    def acquire(self) -> "FolderLock":
        try:
            import fcntl
        except ImportError:  # no flock on this platform: run without the guard
            log.warning("no fcntl: the %s %s is not locked", self.what, self.folder)
            return self
        fh = open(self.path, "a+")
        try:
            fcntl.flock(fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            fh.seek(0)
            holder = fh.read().strip() or "another process"
            fh.close()
            raise RunDirError(f"{self.what} {self.folder} is in use by another {self.command} ({holder}): "
                              f"{self.hint}") from None
        fh.seek(0)
        fh.truncate()
        fh.write(f"pid {os.getpid()} on {socket.gethostname()}, since {time.strftime('%Y-%m-%d %H:%M:%S')}\n")
        fh.flush()
        self._fh = fh
        return self

    def release(self) -> None:
        if self._fh is not None:
            self._fh.close()  # closing the file drops the lock
            self._fh = None

    @property
    def held(self) -> bool:
        return self._fh is not None

    def __enter__(self) -> "FolderLock":
        return self if self.held else self.acquire()

    def __exit__(self, *exc: Any) -> None:
        self.release()

    def __del__(self) -> None:
        self.release()


def lock_output_folder(folder: os.PathLike, command: str, what: str = "output folder") -> FolderLock:
    """Check that ``folder`` is writable (:func:`writable_folder`), create it and take its
    :class:`FolderLock`: the one way a command claims the folder it writes."""
    folder = writable_folder(folder, what, create=True)
    return FolderLock(folder, command, what).acquire()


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
                    ignore: Iterable[str] = (".hydra", LOCK_NAME), ignore_suffixes: Iterable[str] = (".log",)) -> Path:
    """``folder``, unless it already holds files and ``overwrite`` is false (then :class:`RunDirError`
    naming a few of them). Hydra's own files (``ignore``, top-level ``*.log``) and the folder's lock
    do not count."""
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


__all__ = ["FolderLock", "LOCK_NAME", "canonical", "claim_settings", "differing_keys", "lock_output_folder",
           "read_record", "refuse_nonempty", "refuse_other_settings", "writable_file", "writable_folder"]
