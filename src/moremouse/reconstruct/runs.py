"""The output folder of ``moremouse-reconstruct``: its run record, per-frame folders, frames.json.

Layout::

    OUT/.lock                 held (flock) by the run writing this folder: a second run is refused
    OUT/run.json              what made this folder: network fingerprint, input, output settings
    OUT/frames.json           every frame of the last run: status, reason, timings (rewritten after each frame)
    OUT/<frame>/frame.json    a finished frame's record (its presence marks the frame complete)
    OUT/<frame>/...           mesh.{obj,ply,glb}, views.png, input.png, input_mask.png, mask.png, turntable.*,
                              keypoints.{csv,png} (when the frame has keypoints)
    OUT/keypoints*            the run's keypoints, written at the end of a run when any frame has them:
                              keypoints.csv, keypoints_dannce.mat, keypoints.slp, keypoints_smoothed.csv,
                              keypoints_info.json (moremouse.reconstruct.keypoint_outputs)

A frame is built in ``OUT/.<frame>.partial-<pid>/`` and renamed to ``OUT/<frame>/`` only when all of
its files are written, so a frame folder is always complete; a failed or interrupted frame leaves
nothing behind.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Dict, Iterator, List, Optional, Sequence

from ..errors import RunDirError
from ..utils.output_folders import LOCK_NAME
from ..utils.files import write_json as _write_json

RUN_FORMAT = "moremouse-reconstruct/1"
FRAME_JSON = "frame.json"


def write_json(path: Path, obj: Any) -> None:
    """A run file, atomically; values JSON lacks (paths) as strings."""
    _write_json(path, obj, default=str)


def network_fingerprint(net: Any, model_cfg: Any = None) -> str:
    """sha256 over the network's state dict (names, shapes, dtypes, bytes) and its model config: the
    same weights give the same fingerprint whichever file they were loaded from."""
    import torch

    h = hashlib.sha256(json.dumps(model_cfg, sort_keys=True, default=str).encode())
    for name, t in sorted(net.state_dict().items()):
        a = t.detach().cpu().contiguous().reshape(-1)
        h.update(f"{name}:{tuple(t.shape)}:{t.dtype}".encode())
        h.update(a.view(torch.uint8).numpy().tobytes())
    return h.hexdigest()


def _diff(a: Any, b: Any, prefix: str = "") -> List[str]:
    """Dotted keys whose values differ between two JSON-like dicts."""
    if isinstance(a, dict) and isinstance(b, dict):
        out = []
        for k in sorted(set(a) | set(b)):
            out += _diff(a.get(k), b.get(k), f"{prefix}{k}.")
        return out
    return [] if a == b else [prefix.rstrip(".")]


def claim_out(out: Path, record: Dict[str, Any], keys: Sequence[str]) -> bool:
    """Make ``out`` this run's folder. Returns True when it already held this run (resume): the
    entries ``keys`` of its ``run.json`` equal ``record``'s.

    RunDirError when ``out`` holds another checkpoint's or other settings' reconstructions, or
    files that are not a reconstruction's."""
    out = Path(out)
    path = out / "run.json"
    if path.is_file():
        try:
            old = json.loads(path.read_text())
        except ValueError:
            raise RunDirError(f"out={out}: run.json is unreadable; choose another out=") from None
        old = json.loads(json.dumps(old))
        new = json.loads(json.dumps(record, default=str))
        diff = _diff({k: old.get(k) for k in keys}, {k: new.get(k) for k in keys})
        if diff:
            raise RunDirError(f"out={out} holds a reconstruction with another checkpoint or settings (differs in: "
                              f"{', '.join(diff[:8])}); choose another out= or remove that folder")
        return True
    if out.exists() and any(p.name != LOCK_NAME for p in out.iterdir()):
        raise RunDirError(f"out={out} is not empty and is not a moremouse-reconstruct folder (no run.json); "
                          "choose another out=")
    out.mkdir(parents=True, exist_ok=True)
    write_json(path, record)
    return False


def finished_record(folder: Path) -> Optional[Dict[str, Any]]:
    """The frame record of a complete frame folder, or None."""
    try:
        rec = json.loads((folder / FRAME_JSON).read_text())
    except (OSError, ValueError):
        return None
    if rec.get("status") != "ok" or not all((folder / f).is_file() for f in rec.get("outputs", [])):
        return None
    return rec


@contextmanager
def frame_folder(out: Path, name: str) -> Iterator[Path]:
    """A temporary folder for frame ``name``; on success the caller has written ``frame.json`` into
    it and it replaces ``out/name``; on any error it is removed."""
    tmp = Path(out) / f".{name}.partial-{os.getpid()}"
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir(parents=True)
    try:
        yield tmp
        final = Path(out) / name
        if final.exists():  # an incomplete folder of an earlier run (the caller found no valid frame.json)
            shutil.rmtree(final)
        os.replace(tmp, final)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp)


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's live process
        return True
    return True


def sweep_partials(out: Path) -> int:
    """Remove ``.<frame>.partial-<pid>`` folders left by killed runs; returns how many. A partial
    folder whose process is alive (and is not this one) is never removed: it is another run's
    frame in progress (the runner also holds ``out``'s lock, so no other run can be writing)."""
    n = 0
    for p in Path(out).glob(".*.partial-*"):
        if not p.is_dir():
            continue
        pid = p.name.rsplit("-", 1)[-1]
        if pid.isdigit() and int(pid) != os.getpid() and _pid_alive(int(pid)):
            continue
        shutil.rmtree(p)
        n += 1
    return n


def frames_summary(records: List[Dict[str, Any]]) -> Dict[str, Any]:
    count = {s: sum(r["status"] == s for r in records) for s in ("ok", "failed", "skipped")}
    return {**count, "total": len(records),
            "failed_frames": [{"name": r["name"], "reason": r.get("reason")}
                              for r in records if r["status"] == "failed"]}


__all__ = ["claim_out", "finished_record", "frame_folder", "frames_summary", "network_fingerprint", "sweep_partials",
           "write_json", "RUN_FORMAT", "FRAME_JSON"]
