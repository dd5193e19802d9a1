"""Reading torch checkpoint files: one loader for every checkpoint, weights only, one clear line.

Every checkpoint or weights file the project reads (training checkpoints, the LPIPS trunk and
linear layers) goes through :func:`load_torch_file`, which always uses ``weights_only=True``: a
file that needs anything but tensors and plain containers is refused, never unpickled. A missing,
empty, truncated or corrupt file, and one whose weights do not fit the network built from its
config (:func:`load_state_dict_checked`), raise :class:`CheckpointError`, one line naming the file.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any, Dict, List, Mapping, Optional

from ..errors import InputError, InputNotFoundError


class CheckpointError(InputError):
    """A checkpoint or weights file that cannot be used (empty, truncated, corrupt, unsafe, wrong network)."""


def _first_line(text: str, limit: int = 160) -> str:
    line = next((ln.strip() for ln in str(text).splitlines() if ln.strip()), "")
    return line if len(line) <= limit else line[:limit - 3] + "..."


def _unsafe_global(message: str) -> Optional[str]:
    """The Python object ``weights_only=True`` refused to import, from torch's many-line message."""
    if "Weights only load failed" not in message:
        return None
    m = re.search(r"(?:Unsupported global: GLOBAL|unsupported GLOBAL) (\S+)", message)
    return m.group(1) if m else None


def _corruption_detail(exc: BaseException) -> str:
    """A short description of why torch could not read the file (no advice to unpickle it)."""
    message = str(exc)
    if "Weights only load failed" in message:  # not a torch file: a pickle opcode the safe loader lacks
        m = re.search(r"WeightsUnpickler error:\s*(.+)", message, flags=re.S)
        return f"not a torch file: {_first_line(m.group(1)) if m else 'unreadable pickle stream'}"
    first = re.split(r"(?<=\.)\s", _first_line(message, 400))[0]  # torch's first sentence, not its advice
    return f"{type(exc).__name__}: {first[:160] or 'no details'}"


def load_torch_file(path: Any, what: str = "checkpoint", map_location: Any = "cpu") -> Any:
    """``torch.load(path, weights_only=True)`` with one-line errors naming the file.

    Raises:
        InputNotFoundError: no such file.
        CheckpointError: empty, truncated or corrupt, or it holds objects other than tensors and
            plain containers (refused, never unpickled).
    """
    import torch

    p = Path(path).expanduser()
    if not p.is_file():
        raise InputNotFoundError(f"{what} not found: {p}")
    if p.stat().st_size == 0:
        raise CheckpointError(f"{p}: empty {what} file (0 bytes; was it written completely?)")
    try:
        return torch.load(p, map_location=map_location, weights_only=True)
    except Exception as exc:  # torch raises RuntimeError, EOFError, KeyError, UnpicklingError, ...
        unsafe = _unsafe_global(str(exc))
        if unsafe:
            raise CheckpointError(f"{p}: refusing to load this {what}: it needs the Python object {unsafe}; "
                                  "moremouse reads only tensors and plain containers (weights_only=True)") from exc
        raise CheckpointError(f"{p}: not a readable {what}, truncated or corrupt ({_corruption_detail(exc)})") from exc


def load_training_checkpoint(path: Any, map_location: Any = "cpu") -> Dict[str, Any]:
    """A ``moremouse-train`` (Lightning) checkpoint: a dict with ``state_dict`` and ``hyper_parameters``."""
    ckpt = load_torch_file(path, "checkpoint", map_location)
    if not isinstance(ckpt, Mapping) or not isinstance(ckpt.get("state_dict"), Mapping):
        raise CheckpointError(f"{path}: not a moremouse training checkpoint (expected a dict with 'state_dict'; "
                              f"got {type(ckpt).__name__})")
    return dict(ckpt)


def _shape(t: Any) -> tuple:
    return tuple(getattr(t, "shape", ()))


def state_dict_mismatch(expected: Mapping[str, Any], given: Mapping[str, Any], limit: int = 3) -> Optional[str]:
    """None when ``given`` has exactly the keys and shapes of ``expected``, else one line naming the
    first mismatching shapes, missing keys and unexpected keys."""
    shapes = [f"{k}: checkpoint {list(_shape(given[k]))} vs model {list(_shape(v))}"
              for k, v in expected.items() if k in given and _shape(given[k]) != _shape(v)]
    missing = [k for k in expected if k not in given]
    unexpected = [k for k in given if k not in expected]
    parts: List[str] = []
    for label, items in (("shape mismatches", shapes), ("missing keys", missing), ("unexpected keys", unexpected)):
        if items:
            more = f" and {len(items) - limit} more" if len(items) > limit else ""
            parts.append(f"{len(items)} {label} ({'; '.join(items[:limit])}{more})")
    return "; ".join(parts) or None


def load_state_dict_checked(module: Any, state: Mapping[str, Any], source: Any, what: str = "network") -> None:
    """``module.load_state_dict(state, strict=True)``, but a checkpoint whose architecture differs
    from the module (another config) gives one :class:`CheckpointError` line instead of torch's
    size-mismatch traceback."""
    problem = state_dict_mismatch(module.state_dict(), state)
    if problem:
        raise CheckpointError(f"{source}: the checkpoint's weights do not fit the {what} built from its config: "
                              f"{problem}")
    module.load_state_dict(state, strict=True)


__all__ = ["CheckpointError", "load_torch_file", "load_training_checkpoint", "state_dict_mismatch",
           "load_state_dict_checked"]
