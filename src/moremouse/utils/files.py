"""Reading the project's text inputs (text, JSON, TOML, YAML) with one-line errors naming the file.

A missing file raises :class:`~moremouse.errors.InputNotFoundError`; a file that is binary, not
UTF-8 or does not parse raises :class:`~moremouse.errors.InputError` with the path, what the file
was expected to be (``what``) and where it stops parsing.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

from ..errors import InputError, InputNotFoundError


def _first_line(text: Any, limit: int = 200) -> str:
    line = next((ln.strip() for ln in str(text).splitlines() if ln.strip()), "")
    return line if len(line) <= limit else line[:limit - 3] + "..."


def existing_file(path: os.PathLike, what: str = "file") -> Path:
    """``path`` as a Path; InputNotFoundError naming ``what`` when it is not a file."""
    p = Path(path).expanduser()
    if not p.is_file():
        raise InputNotFoundError(f"{what} not found: {p}")
    return p


def read_text(path: os.PathLike, what: str = "text file") -> str:
    """The file's UTF-8 text; a binary or non-UTF-8 file is an InputError naming it."""
    p = existing_file(path, what)
    try:
        return p.read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise InputError(f"{p}: not a UTF-8 text file (byte {exc.start} is {exc.object[exc.start:exc.start + 1]!r}; "
                         f"expected {what}, is it a binary file?)") from exc
    except OSError as exc:
        raise InputError(f"{p}: cannot read {what} ({exc.strerror or type(exc).__name__})") from exc


def parse_json(text: str, source: Any, what: str = "JSON file") -> Any:
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise InputError(f"{source}: not valid JSON ({exc.msg} at line {exc.lineno} column {exc.colno}; "
                         f"expected {what})") from exc


def read_json(path: os.PathLike, what: str = "JSON file") -> Any:
    """The parsed JSON document of ``path``."""
    return parse_json(read_text(path, what), Path(path).expanduser(), what)


def read_toml(path: os.PathLike, what: str = "TOML file") -> dict:
    """The parsed TOML document of ``path``."""
    try:
        import tomllib  # py>=3.11
    except ModuleNotFoundError:  # pragma: no cover - python 3.10
        import tomli as tomllib

    text = read_text(path, what)
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"{Path(path).expanduser()}: not valid TOML ({_first_line(exc)}; expected {what})") from exc


def read_yaml(path: os.PathLike, what: str = "YAML file") -> Any:
    """``OmegaConf`` node of the YAML file ``path``."""
    import yaml
    from omegaconf import OmegaConf

    text = read_text(path, what)
    try:
        return OmegaConf.create(text)
    except (yaml.YAMLError, ValueError) as exc:  # omegaconf also refuses a document that is not a mapping/list
        mark, problem = getattr(exc, "problem_mark", None), getattr(exc, "problem", None)
        detail = (f"{problem} at line {mark.line + 1} column {mark.column + 1}" if mark is not None and problem
                  else _first_line(exc))
        raise InputError(f"{Path(path).expanduser()}: not valid YAML ({detail}; expected {what})") from exc


def write_json(path: os.PathLike, obj: Any, default: Any = None) -> None:
    """``obj`` as indented JSON at ``path``, written atomically (``default``: as :func:`json.dumps`)."""
    from .paths import atomic_path

    with atomic_path(path, ".json") as tmp:
        tmp.write_text(json.dumps(obj, indent=1, default=default))


__all__ = ["existing_file", "read_text", "parse_json", "read_json", "read_toml", "read_yaml", "write_json"]
