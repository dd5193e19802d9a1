"""Weights the project trained itself with its own command and ships (``released/``).

Each release is a weights-only checkpoint (``<name>.pt``: ``hyper_parameters.model`` and the
network's ``state_dict``, loadable with ``torch.load(weights_only=True)``, the same layout as a
``moremouse-train`` checkpoint) and a card (``<name>.json``) with the config, the command, the
commit, the sha256 of the ``.pt`` and the held-out figures it reached. ``moremouse-reconstruct``
uses :data:`DEFAULT` when no ``ckpt_path`` is given.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any, Dict

from ..utils.checkpoint import CheckpointError

#: folder of the released weights inside the installed package
RELEASE_DIR = Path(__file__).resolve().parent / "released"
#: the release ``moremouse-reconstruct`` uses by default
DEFAULT = "moremouse_tiny"
#: the pose estimator (viewpoint, Ψ_l, keypoints: :mod:`moremouse.pose`) used when none is given
POSE_DEFAULT = "moremouse_pose_tiny"


def sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def card(name: str = DEFAULT) -> Dict[str, Any]:
    """The release card of ``name`` (config, command, commit, sha256, figures)."""
    path = RELEASE_DIR / f"{name}.json"
    if not path.is_file():
        raise CheckpointError(f"no released weights named {name!r} in {RELEASE_DIR} (known: "
                              f"{sorted(p.stem for p in RELEASE_DIR.glob('*.json')) or 'none'})")
    return json.loads(path.read_text())


def released_checkpoint(name: str = DEFAULT, verify: bool = True) -> Path:
    """Path of the released weights ``name``; with ``verify`` its sha256 must match the card's
    (one-line :class:`CheckpointError` otherwise: a truncated or replaced file is never loaded)."""
    info = card(name)
    path = RELEASE_DIR / info["file"]
    if not path.is_file():
        raise CheckpointError(f"released weights {name!r}: {path} is missing (the card names it)")
    if verify:
        digest = sha256(path)
        if digest != info["sha256"]:
            raise CheckpointError(f"released weights {name!r}: {path} has sha256 {digest[:16]}…, the card says "
                                  f"{info['sha256'][:16]}… (a damaged or replaced file; reinstall the package)")
    return path


__all__ = ["RELEASE_DIR", "DEFAULT", "POSE_DEFAULT", "card", "released_checkpoint", "sha256"]
