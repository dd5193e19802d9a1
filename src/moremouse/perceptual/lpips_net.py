"""One place that builds the LPIPS (AlexNet) network for both the training loss and the metric.

It lives outside ``moremouse.losses`` so that the metrics need not import the training losses
(``moremouse.losses.lpips_net`` is kept as an alias of this module).

The ``lpips`` package ships only its linear calibration layers; its AlexNet trunk normally comes
from torchvision's ImageNet download, which is impossible offline. We therefore always construct
``lpips.LPIPS(pretrained=False, pnet_rand=True)`` (that path never calls the network: torchvision
builds an untrained AlexNet) and then load, with ``weights_only=True``,

* the linear layers from the copy inside the installed ``lpips`` package, and
* the trunk from the torchvision checkpoint ``alexnet-owt-7be5be79.pth``, looked up in this order:
  the ``trunk`` argument / config key, ``$MOREMOUSE_LPIPS_TRUNK``, ``torch.hub.get_dir()/checkpoints``.

When no trunk file exists, :class:`LpipsUnavailable` is raised, telling where to put it, unless the
caller explicitly passes ``allow_random_trunk=True``: then the trunk stays random (seeded, so runs are
reproducible), a loud warning is logged, and :attr:`LpipsHandle.status` says so; the training and
evaluation code writes that status into every results file.
"""

from __future__ import annotations

import hashlib
import inspect
import logging
import os
import re
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Dict, Optional, Tuple

import torch
from torch import Tensor, nn

from ..errors import InputNotFoundError
from ..utils.checkpoint import CheckpointError, load_torch_file

log = logging.getLogger(__name__)

TRUNK_ENV = "MOREMOUSE_LPIPS_TRUNK"
TRUNK_FILE = "alexnet-owt-7be5be79.pth"
TRUNK_SHA256_PREFIX = "7be5be79"  # torch.hub names checkpoints by the first hex digits of their SHA-256
STATUS_IMAGENET = "imagenet"
STATUS_RANDOM = "random_trunk (not comparable with published LPIPS)"
RANDOM_TRUNK_SEED = 0


class LpipsUnavailable(InputNotFoundError):
    """The ImageNet AlexNet trunk is not on disk and a random trunk was not explicitly allowed
    (a user error: one line from the CLIs; still a FileNotFoundError)."""


@dataclass
class LpipsHandle:
    """A frozen LPIPS network and a one-line description of where its trunk came from."""

    net: nn.Module
    status: str
    trunk_path: Optional[str] = None

    def distance(self, pred: Tensor, target: Tensor) -> Tensor:
        """Per-image LPIPS distance.

        Args:
            pred, target: (B, H, W, 3) channel-last images in [0, 1].
        Returns:
            (B,) distances (differentiable w.r.t. the inputs; the network itself is frozen).
        """
        if pred.shape != target.shape or pred.dim() != 4 or pred.shape[-1] != 3:
            raise ValueError(f"LPIPS expects two (B,H,W,3) images, got {tuple(pred.shape)} and {tuple(target.shape)}")
        dev = pred.device
        if next(self.net.parameters()).device != dev:
            self.net.to(dev)
        # lpips expects (B,3,H,W) in [-1, 1]
        x = pred.permute(0, 3, 1, 2).float() * 2.0 - 1.0
        y = target.permute(0, 3, 1, 2).float() * 2.0 - 1.0
        return self.net(x, y, normalize=False).reshape(-1)


def default_trunk_path() -> Path:
    """Where torchvision would cache the ImageNet AlexNet checkpoint."""
    return Path(torch.hub.get_dir()) / "checkpoints" / TRUNK_FILE


def find_trunk(trunk: Optional[str] = None) -> Tuple[Optional[Path], list]:
    """Resolve the trunk checkpoint. Returns (path or None, list of places looked at)."""
    looked = []
    if trunk:
        p = Path(trunk).expanduser()
        if not p.is_file():  # an explicit path that is wrong is a user error, not a fallback case
            raise LpipsUnavailable(f"LPIPS trunk file {p} given in the config does not exist "
                                   f"(expected torchvision's {TRUNK_FILE})")
        return p, [str(p)]
    env = os.environ.get(TRUNK_ENV)
    if env:
        p = Path(env).expanduser()
        if not p.is_file():
            raise LpipsUnavailable(f"${TRUNK_ENV}={env} does not point to a file (expected torchvision's {TRUNK_FILE})")
        return p, [str(p)]
    p = default_trunk_path()
    looked.append(str(p))
    return (p if p.is_file() else None), looked


def _load_trunk(net: nn.Module, path: Path) -> None:
    """Copy torchvision ``features.<i>.*`` tensors into lpips' ``slice<k>.<i>.*`` layers."""
    sd = load_torch_file(path, "LPIPS trunk checkpoint")
    if not isinstance(sd, dict):
        raise CheckpointError(f"{path}: expected a state dict of torchvision AlexNet, got {type(sd).__name__}")
    trunk = net.net
    own = trunk.state_dict()
    new = {}
    for name in own:  # e.g. "slice2.3.weight" <- "features.3.weight"
        m = re.fullmatch(r"slice\d+\.(\d+)\.(weight|bias)", name)
        src = f"features.{m.group(1)}.{m.group(2)}" if m else None
        if src not in sd or sd[src].shape != own[name].shape:
            raise CheckpointError(f"{path}: missing or mis-shaped {src!r} (expected torchvision AlexNet {TRUNK_FILE})")
        new[name] = sd[src]
    trunk.load_state_dict(new, strict=True)


def _sha256_prefix(path: Path, n: int = 8) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 22), b""):
            h.update(block)
    return h.hexdigest()[:n]


def _lin_weights_path(lpips_mod) -> Path:
    return Path(inspect.getfile(lpips_mod.LPIPS)).parent / "weights" / "v0.1" / "alex.pth"


_CACHE: Dict[Tuple[str, bool], LpipsHandle] = {}


def get_lpips(trunk: Optional[str] = None, allow_random_trunk: bool = False) -> LpipsHandle:
    """Build (once per process and trunk) the frozen LPIPS-Alex network.

    Args:
        trunk: path of torchvision's ``alexnet-owt-7be5be79.pth``; default: ``$MOREMOUSE_LPIPS_TRUNK``,
            then the torch hub cache.
        allow_random_trunk: when no trunk is found, use a seeded random AlexNet instead of raising.
    Raises:
        LpipsUnavailable: no trunk file and ``allow_random_trunk`` is false.
    """
    import lpips

    path, looked = find_trunk(trunk)
    if path is None and not allow_random_trunk:
        raise LpipsUnavailable(
            f"LPIPS needs torchvision's ImageNet AlexNet weights ({TRUNK_FILE}), which cannot be downloaded "
            f"here. Put the file at {default_trunk_path()} or point ${TRUNK_ENV} (or the config key "
            f"'trunk') at it. Looked in: {', '.join(looked)}. To run anyway with a random trunk "
            f"(numbers not comparable with published LPIPS) set allow_random_trunk: true.")
    key = (str(path) if path is not None else "<random>", path is None)
    if key in _CACHE:
        return _CACHE[key]
    with torch.random.fork_rng(devices=[]), warnings.catch_warnings():
        warnings.filterwarnings("ignore", category=UserWarning, module="torchvision")  # pretrained= deprecation
        torch.manual_seed(RANDOM_TRUNK_SEED)  # a random trunk must at least be the same in every run
        net = lpips.LPIPS(pretrained=False, net="alex", pnet_rand=True, verbose=False)
    lin = load_torch_file(_lin_weights_path(lpips), "lpips linear weights")
    missing, unexpected = net.load_state_dict(lin, strict=False)
    if unexpected or any(re.match(r"lin\d", k) for k in missing):
        raise ValueError(f"lpips linear weights {_lin_weights_path(lpips)} do not match the network")
    if path is not None:
        _load_trunk(net, path)
        digest = _sha256_prefix(path)
        status = STATUS_IMAGENET if digest == TRUNK_SHA256_PREFIX else (
            f"custom_trunk ({path.name}, sha256 {digest}..., not the torchvision ImageNet file)")
    else:
        status = STATUS_RANDOM
        log.warning("!!! LPIPS is using a RANDOM AlexNet trunk (allow_random_trunk: true). LPIPS values are "
                    "NOT comparable with published numbers; put %s at %s for real LPIPS. !!!",
                    TRUNK_FILE, default_trunk_path())
    net.eval()
    for p in net.parameters():
        p.requires_grad_(False)
    handle = LpipsHandle(net, status, str(path) if path is not None else None)
    _CACHE[key] = handle
    return handle


def lpips_or_reason(trunk: Optional[str] = None, allow_random_trunk: bool = False) -> Tuple[Optional[LpipsHandle], str]:
    """(handle, status) or (None, reason) — for evaluation code that must go on without LPIPS."""
    try:
        h = get_lpips(trunk, allow_random_trunk)
        return h, h.status
    except LpipsUnavailable as exc:
        return None, f"unavailable: {exc}"


__all__ = ["LpipsHandle", "LpipsUnavailable", "get_lpips", "lpips_or_reason", "find_trunk", "default_trunk_path",
           "STATUS_IMAGENET", "STATUS_RANDOM", "TRUNK_ENV", "TRUNK_FILE"]
