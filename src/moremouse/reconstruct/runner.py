"""``moremouse-reconstruct``'s run: every frame of the input through :class:`FramePipeline`, resumable,
failure-isolated, with ``frames.json`` kept current (layout: :mod:`moremouse.reconstruct.runs`).

Exit status (``main``): 0 when at least one frame is reconstructed or already complete, 1 when every
frame failed, 2 for a user error before any frame ran (bad config, missing checkpoint / input, an
``out`` that belongs to another run).

Keypoints: a frame record with a ``"keypoints"`` entry (the estimator's record,
:mod:`moremouse.reconstruct.keypoint_outputs`) is stored in its ``frame.json`` in the JSON form of
:func:`~moremouse.reconstruct.keypoint_outputs.keypoints_json`; at the end of a run, when any frame
of the run (reconstructed now, or complete from an earlier run) has keypoints, the per-run files
(``keypoints.csv``, ``keypoints_dannce.mat``, ``keypoints.slp``, ``keypoints_smoothed.csv`` for a
video or a folder of more than one frame, ``keypoints_info.json``) are written into ``out``.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any, Dict, List, Optional

from ..errors import ConfigError, MoReMouseError, RunDirError, one_line
from .config import ReconstructConfig
from .inputs import Frame, InputSet
from .keypoint_outputs import keypoints_from_json, keypoints_json, write_run_keypoints
from .masks import MaskSource
from .pipeline import EmptyMeshError, FramePipeline, Timer
from ..utils.output_folders import lock_output_folder, writable_folder
from .camera import load_calibration
from .runs import (FRAME_JSON, RUN_FORMAT, claim_out, finished_record, frame_folder, frames_summary,
                   network_fingerprint, sweep_partials, write_json)

log = logging.getLogger("moremouse.reconstruct")
#: how the messages name the output folder
OUT_WHAT = "reconstruction folder (out=)"
#: keys of run.json that must match for a rerun to resume into the same ``out``
RECORD_KEYS = ("format", "network", "input", "settings")


def _device(name: str) -> str:
    """``name`` when it is a device this machine has (``cpu``, ``cuda``, ``cuda:N``), else one line."""
    import torch

    try:
        dev = torch.device(str(name))
    except (RuntimeError, TypeError, ValueError):
        dev = None
    if dev is None or dev.type not in ("cpu", "cuda"):
        raise ConfigError(f"device must be cpu, cuda or cuda:N, got {name!r}")
    if dev.type == "cuda":
        if not torch.cuda.is_available():
            raise ConfigError(f"device={name} but CUDA is not available here; use device=cpu")
        if dev.index is not None and dev.index >= torch.cuda.device_count():
            raise ConfigError(f"device={name} but this machine has {torch.cuda.device_count()} CUDA device(s) "
                              f"(cuda:0 .. cuda:{torch.cuda.device_count() - 1})")
    return str(name)


def _refuse_assets(out: Path) -> None:
    """Outputs never go inside the shared asset folder (its frames may not be redistributed)."""
    from ..utils.paths import assets_dir

    root = assets_dir()
    o = out.resolve()
    if root is not None and (o == root.resolve() or root.resolve() in o.parents):
        raise RunDirError(f"refusing to write outputs into {out} inside the asset folder {root}")


def _network_id(net: Any) -> str:
    hints = {k: str(getattr(net, k, None)) for k in ("frame", "lift", "input_camera")}
    r = net.renderer
    hints["renderer"] = f"{type(r).__name__}:{getattr(r, 'density_bias', None)}:{getattr(r, 'activation_name', None)}"
    return network_fingerprint(net, hints)


class Run:
    """One invocation: the network, the frames, the masks and the output folder."""

    def __init__(self, cfg: ReconstructConfig, net: Any = None):
        from ..evaluation.real_frame import RealFrameConfig, load_checkpoint_network, preprocess_settings

        if not cfg.out:
            raise ConfigError("give out=DIR for the reconstructions")
        self.cfg, self.out = cfg, Path(cfg.out).expanduser()
        _refuse_assets(self.out)
        writable_folder(self.out, OUT_WHAT)  # a file, or a folder nobody may write: before any work
        cfg.device = _device(cfg.device)
        self.inputs = InputSet(cfg.input, cfg.pattern, cfg.stride, cfg.max_frames)
        if cfg.camera.calibration:  # read (and checked: finite, non-singular K) once, before any frame
            load_calibration(cfg.camera.calibration, cfg.camera.view)
        self.net = (net if net is not None else load_checkpoint_network(cfg.ckpt_path)).to(cfg.device).eval()
        pre = RealFrameConfig(input_fraction=cfg.preprocess.input_fraction, input_size=cfg.preprocess.input_size)
        self.settings = preprocess_settings(self.net, pre, cfg.ckpt_path)
        self.masks = MaskSource(cfg.mask, self.inputs, cfg.segmenter)
        self.pipeline = FramePipeline(self.net, self.settings, cfg)
        settings = {**cfg.output_settings(), "mask": self.masks.describe(),
                    "resolved_preprocess": {k: v for k, v in self.settings.items() if k != "sources"}}
        self.record = {"format": RUN_FORMAT, "network": _network_id(self.net), "input": str(self.inputs.path.resolve()),
                       "settings": settings, "checkpoint": str(cfg.ckpt_path) if cfg.ckpt_path else None}
        self.records: List[Dict[str, Any]] = []
        self.keypoint_files: Dict[str, Path] = {}

    def frame(self, fr: Frame) -> Dict[str, Any]:
        """Reconstruct (or skip) one frame; never raises for a bad frame."""
        rec: Dict[str, Any] = {"name": fr.name, "source": fr.source, "index": fr.index}
        done = finished_record(self.out / fr.name)
        if done is not None:
            return {**done, "status": "skipped", "reason": "complete from an earlier run"}
        timer = Timer(self.cfg.device)
        try:
            with timer("read"):
                rgb, alpha = fr.load()
            with timer("segment"):
                mask, mask_src = self.masks.mask_for(fr, rgb, alpha)
            with frame_folder(self.out, fr.name) as tmp:
                res = self.pipeline.run(rgb, mask, tmp, timer)
                rec.update(status="ok", reason=None, image_size=[rgb.shape[1], rgb.shape[0]], mask_source=mask_src,
                           notes=fr.notes, **res, timings=timer.done())
                if rec.get("keypoints") is not None:  # checked; numpy arrays -> JSON
                    rec["keypoints"] = keypoints_json(rec["keypoints"])
                write_json(tmp / FRAME_JSON, rec)
        except KeyboardInterrupt:
            raise
        except Exception as exc:  # one bad frame never stops the others
            expected = isinstance(exc, (MoReMouseError, EmptyMeshError))
            log.warning("frame %s failed: %s", fr.name, one_line(exc), exc_info=not expected)
            rec.update(status="failed", reason=f"{type(exc).__name__}: {one_line(exc)}", notes=fr.notes,
                       timings=timer.done())
        return rec

    def write_frames_json(self) -> None:
        extra = {"keypoint_files": sorted(p.name for p in self.keypoint_files.values())} if self.keypoint_files else {}
        write_json(self.out / "frames.json", {"format": RUN_FORMAT, "checkpoint": self.record["checkpoint"],
                                              "input": self.record["input"], "frames": self.records,
                                              "summary": frames_summary(self.records), **extra})

    def write_keypoints(self) -> Dict[str, Path]:
        """The per-run keypoint files of this run's frames (none when no frame has keypoints).
        A frame whose stored keypoints cannot be read counts as a frame without keypoints."""
        frames, sources, indices = [], [], []
        for r in self.records:
            if "index" not in r:  # the entry of a video that stopped decoding
                continue
            kp = None
            if r["status"] in ("ok", "skipped") and r.get("keypoints") is not None:
                try:
                    kp = keypoints_from_json(r["keypoints"], f"keypoints of frame {r['name']}")
                except MoReMouseError as exc:
                    log.warning("frame %s: its keypoints are left out of the run files: %s", r["name"], one_line(exc))
            frames.append((r["name"], kp))
            sources.append(r["source"])
            indices.append(int(r["index"]))
        if not any(kp is not None for _, kp in frames):
            return {}
        video = self.inputs.kind == "video"  # a folder's frames: their position in this run (stride may change)
        try:
            return write_run_keypoints(self.out, frames, source=self.inputs.path if video else sources,
                                       indices=indices if video else None,
                                       smooth=self.inputs.kind in ("video", "folder") and len(frames) > 1)
        except MoReMouseError as exc:  # the frames themselves are complete
            log.warning("per-run keypoint files not written: %s", one_line(exc))
            return {}

    def __call__(self) -> Dict[str, Any]:
        # one run at a time writes ``out`` (a second is refused in one line and never sweeps our partials)
        with lock_output_folder(self.out, "moremouse-reconstruct", OUT_WHAT):
            self.masks.prepare()
            resumed = claim_out(self.out, self.record, RECORD_KEYS)
            sweep_partials(self.out)
            return self._frames(resumed)

    def _frames(self, resumed: bool) -> Dict[str, Any]:
        from tqdm import tqdm

        bar = tqdm(total=self.inputs.total, desc="reconstruct", unit="frame", disable=not self.cfg.progress)
        frames = iter(self.inputs)
        while True:
            try:
                fr = next(frames)
            except StopIteration:
                break
            except MoReMouseError as exc:  # a video that stops decoding part-way
                self.records.append({"name": "video", "source": str(self.inputs.path), "status": "failed",
                                     "reason": f"{type(exc).__name__}: {one_line(exc)}"})
                self.write_frames_json()
                break
            self.records.append(self.frame(fr))
            self.write_frames_json()
            bar.update(1)
            bar.set_postfix({s: sum(r["status"] == s for r in self.records) for s in ("ok", "failed", "skipped")})
        bar.close()
        if not self.records:
            raise ConfigError(f"input {self.inputs.path} gave no frames")
        self.keypoint_files = self.write_keypoints()
        if self.keypoint_files:
            self.write_frames_json()
        summary = frames_summary(self.records)
        summary["keypoint_files"] = {k: str(p) for k, p in self.keypoint_files.items()}
        summary.update(out=str(self.out), resumed=resumed, exit_code=1 if summary["failed"] == summary["total"] else 0)
        return summary


def run_reconstruction(cfg: ReconstructConfig, net: Any = None) -> Dict[str, Any]:
    """Run ``cfg`` (with ``net`` instead of loading ``cfg.ckpt_path``); returns the frames summary
    (counts, failed frames with reasons, ``exit_code``)."""
    return Run(cfg, net)()


def report(summary: Dict[str, Any]) -> str:
    """The closing lines printed by the CLI."""
    lines = [f"{summary['ok']} reconstructed, {summary['skipped']} already complete, {summary['failed']} failed "
             f"of {summary['total']} frames -> {summary['out']}"]
    lines += [f"  failed {f['name']}: {f['reason']}" for f in summary["failed_frames"]]
    if summary.get("keypoint_files"):
        lines.append("keypoints: " + ", ".join(sorted(Path(p).name for p in summary["keypoint_files"].values())))
    return "\n".join(lines)


__all__ = ["Run", "run_reconstruction", "report", "RECORD_KEYS"]
