"""``moremouse-train``'s hold on its run folder: one run per folder, checks before any write.

:func:`open_run`, called before anything is written, in this order:

1. checks the config's types and sizes (:mod:`moremouse.utils.config_checks`);
2. finds the run folder (Hydra's, or the resumed checkpoint's run) and takes an exclusive lock on
   ``RUN/.lock`` (``flock``; the OS drops it when the process dies, so a killed run never leaves
   a stale lock). A second run into a locked folder is refused with one line;
3. a new run refuses a folder that already holds checkpoints; a resume (``ckpt_path``) refuses a
   config whose ``model`` / ``loss`` / ``optim`` / ... differ from the checkpoint's hyper-parameters
   (one line naming the keys);
4. only then writes the config: ``config.yaml`` + ``.hydra/`` for a new run; for the N-th resume
   ``config-resume-N.yaml`` + ``.hydra/resume-N/``, so the run's original config is never replaced.

Only global rank 0 locks and writes: the other DDP ranks re-run the command into the same folder.
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Dict, List, Mapping, Optional

from omegaconf import DictConfig, OmegaConf

from ..errors import ConfigError, InputNotFoundError, RunDirError
from ..utils.config_checks import check_config
from ..utils.output_folders import LOCK_NAME, FolderLock, writable_folder
from ..utils.paths import atomic_path

log = logging.getLogger("moremouse.train")
#: checkpoint hyper-parameters that are not settings of the run (paths inside the run folder)
IGNORED_HPARAMS = ("visuals",)
TRAIN_GROUPS = ("train", "data", "eval")


def is_global_zero() -> bool:
    """True unless the launcher marked this process as a non-zero rank (DDP children, SLURM tasks)."""
    for var in ("RANK", "LOCAL_RANK", "SLURM_PROCID", "JSM_NAMESPACE_RANK"):
        if os.environ.get(var, "0") not in ("", "0"):
            return False
    return os.environ.get("NODE_RANK", "0") in ("", "0")


class RunLock(FolderLock):
    """Exclusive ``flock`` on ``<run_dir>/.lock`` (:class:`moremouse.utils.output_folders.FolderLock`)
    for as long as this object is open."""

    def __init__(self, run_dir: Path) -> None:
        super().__init__(run_dir, "moremouse-train", "run directory",
                         "wait for it to finish, or train into another folder (hydra.run.dir=...)")


def resolve_run_dir(cfg: DictConfig) -> Path:
    """The run folder: Hydra's, or — when resuming — the folder of the checkpoint's run.

    A new run refuses a folder that already holds checkpoints: training there would interleave
    two runs' checkpoints (Lightning versions the names) and overwrite the first run's logs.
    """
    if cfg.get("ckpt_path"):
        ckpt = Path(cfg.ckpt_path)
        if not ckpt.is_file():
            raise InputNotFoundError(f"ckpt_path not found: {ckpt}")
        from ..systems.stages import run_dir_of_checkpoint

        found = run_dir_of_checkpoint(str(ckpt))  # RUN/checkpoints/x.ckpt or RUN/stage2/checkpoints/x.ckpt
        if found is not None:
            return found
    run_dir = Path(cfg.paths.output_dir)
    held = [d for d in (run_dir / "checkpoints", run_dir / "stage2" / "checkpoints") if any(d.glob("*.ckpt"))]
    if not cfg.get("ckpt_path") and held:
        raise RunDirError(f"run directory {run_dir} already holds the checkpoints of a run: resume it with "
                          f"ckpt_path={held[-1] / 'last.ckpt'}, or train into a new folder (hydra.run.dir=...)")
    return run_dir


def _flatten(node: Any, prefix: str = "") -> Dict[str, Any]:
    if isinstance(node, Mapping):
        out: Dict[str, Any] = {}
        for k, v in node.items():
            out.update(_flatten(v, f"{prefix}{k}."))
        return out or {prefix[:-1]: {}}
    if isinstance(node, tuple):
        node = list(node)
    return {prefix[:-1]: node}


def hparam_differences(hparams: Mapping[str, Any], cfg: DictConfig) -> List[str]:
    """``key (checkpoint X, config Y)`` for every leaf of the checkpoint's hyper-parameters whose
    top-level key the config has and whose value differs (keys on one side only count too)."""
    diffs: List[str] = []
    for top, saved in hparams.items():
        if top in IGNORED_HPARAMS or top not in cfg:
            continue
        now = cfg.get(top)
        now = OmegaConf.to_container(now, resolve=True) if OmegaConf.is_config(now) else now
        a, b = _flatten(saved, f"{top}."), _flatten(now, f"{top}.")
        for key in sorted(set(a) | set(b)):
            va, vb = a.get(key, "<absent>"), b.get(key, "<absent>")
            if va != vb:
                diffs.append(f"{key} (checkpoint {va!r}, config {vb!r})")
    return diffs


def check_resume(cfg: DictConfig, ckpt_path: Path) -> None:
    """Refuse a resume whose config differs from the checkpoint's hyper-parameters."""
    from ..utils.checkpoint import CheckpointError, load_torch_file

    ckpt = load_torch_file(ckpt_path, "checkpoint")
    hp = ckpt.get("hyper_parameters") if isinstance(ckpt, Mapping) else None
    if not isinstance(hp, Mapping):
        raise CheckpointError(f"{ckpt_path}: not a moremouse-train checkpoint (no hyper_parameters)")
    from ..systems.stages import checkpoint_stage, stage2_config

    diffs = hparam_differences(hp, stage2_config(cfg) if checkpoint_stage(str(ckpt_path)) == 2 else cfg)
    if diffs:
        shown = "; ".join(diffs[:6]) + (f"; and {len(diffs) - 6} more" if len(diffs) > 6 else "")
        raise ConfigError(f"ckpt_path {ckpt_path} was trained with other settings: {shown}. A resume continues "
                          "the same run: drop these overrides (the run's config.yaml has its settings), or start "
                          "a new run")


def next_resume_index(run_dir: Path) -> int:
    taken = [int(p.stem.rsplit("-", 1)[1]) for p in Path(run_dir).glob("config-resume-*.yaml")
             if p.stem.rsplit("-", 1)[1].isdigit()]
    return max(taken, default=0) + 1


def _save_config(cfg: DictConfig, path: Path) -> None:
    with atomic_path(path) as tmp:
        OmegaConf.save(cfg, tmp, resolve=False)


def write_run_config(cfg: DictConfig, run_dir: Path, resume: bool) -> Optional[int]:
    """``config.yaml`` + ``.hydra/`` (new run) or ``config-resume-N.yaml`` + ``.hydra/resume-N/``
    (a resume of a folder that has a config); returns N, or None for a new run."""
    from ._hydra import write_hydra_snapshot

    n = next_resume_index(run_dir) if resume and (run_dir / "config.yaml").exists() else None
    name, sub = ("config.yaml", ".hydra") if n is None else (f"config-resume-{n}.yaml", f".hydra/resume-{n}")
    _save_config(cfg, run_dir / name)
    try:
        write_hydra_snapshot(cfg, run_dir / sub)
    except ValueError:  # no Hydra app running (tests calling run() directly)
        pass
    return n


@dataclass
class OpenRun:
    """A run folder this process holds (the lock is dropped with :meth:`close` or on exit)."""

    run_dir: Path
    lock: Optional[RunLock]
    resume_index: Optional[int] = None

    def close(self) -> None:
        if self.lock is not None:
            self.lock.release()


def open_run(cfg: DictConfig, resolve: Callable[[DictConfig], Path] = resolve_run_dir) -> OpenRun:
    """Check, lock and record a training run before any work (see the module docstring)."""
    check_config(cfg, TRAIN_GROUPS)
    run_dir = resolve(cfg)
    if not is_global_zero():
        return OpenRun(run_dir, None)
    writable_folder(run_dir, "run directory", create=True)
    lock = RunLock(run_dir).acquire()
    try:
        resolve(cfg)  # again, under the lock: another run may have written checkpoints meanwhile
        resume = bool(cfg.get("ckpt_path"))
        if resume:
            check_resume(cfg, Path(cfg.ckpt_path))
        n = write_run_config(cfg, run_dir, resume)
    except BaseException:
        lock.release()
        raise
    if n is not None:
        log.info("resume %d of %s: config in config-resume-%d.yaml", n, run_dir, n)
    return OpenRun(run_dir, lock, n)


__all__ = ["LOCK_NAME", "OpenRun", "RunLock", "check_resume", "hparam_differences", "is_global_zero", "open_run",
           "resolve_run_dir", "write_run_config"]
