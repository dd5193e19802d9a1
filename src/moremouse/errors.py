"""The project's user-error type.

A :class:`MoReMouseError` means *the input is wrong*, not the code: the command-line tools print it
as one line (``error: <message>``) and exit with status 2. Every other exception is treated as a
bug and keeps its traceback. Raise the most specific subclass, and write the message so that it
names what is wrong and where (the config key, the file, the shard member) and, where there is
one, the fix.

The subclasses also derive from the built-in exception a caller would have caught before
(``ValueError``, ``FileNotFoundError``, ``FileExistsError``), so ``except ValueError`` keeps working.
"""

from __future__ import annotations


class MoReMouseError(Exception):
    """A user error: one line, non-zero exit (status 2), no traceback."""


class ConfigError(MoReMouseError, ValueError):
    """A config value has the wrong type, size or range, or two values do not fit together."""


class InputError(MoReMouseError, ValueError):
    """An input file or folder exists but cannot be used (corrupt, truncated, wrong format)."""


class InputNotFoundError(InputError, FileNotFoundError):
    """A file or folder the user named (or the config implies) does not exist."""


class RunDirError(MoReMouseError, FileExistsError, ValueError):
    """An output folder cannot be used: another run holds it, it holds other content or results
    made with other settings, or writing would replace results."""


def one_line(exc: BaseException) -> str:
    """``exc`` as the single line the CLIs print: its message (first line only, stripped), or the
    exception type's name when the message is empty."""
    text = str(exc).strip()
    first = text.splitlines()[0].strip() if text else ""
    return first or type(exc).__name__
