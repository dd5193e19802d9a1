"""``moremouse-capture`` as a function: config dict -> capture folder (+ preview)."""

from __future__ import annotations

import logging
import os
from pathlib import Path
from typing import Callable, Dict, Optional

import torch

from ..errors import ConfigError
from ..registry import build_from_cfg
from ..utils.images import background_color
from ..utils.output_folders import FolderLock
from .loader import CaptureSequence
from .preview import write_preview
from .synth import arena_center, capture_cameras, render_capture, shift_poses
from .writer import CaptureWriter, ensure_writable_dir

log = logging.getLogger(__name__)


def _offset(cfg: dict, cams) -> list:
    a = cfg.get("arena_center", "auto")
    if a in (None, "none", "origin"):
        return [0.0, 0.0, 0.0]
    if a == "auto":
        return [round(float(x), 3) for x in arena_center(cams)]
    if isinstance(a, (list, tuple)) and len(a) == 3:
        return [float(x) for x in a]
    raise ConfigError(f"arena_center must be 'auto', null or [x, y, z] mm, got {a!r}")


def run_capture(cfg: dict, out: os.PathLike, on_frame: Optional[Callable[[int], None]] = None) -> Dict[str, object]:
    """Render (or resume) a synthetic capture into ``out``; returns stats incl. the folder."""
    T = cfg.get("num_frames", 0)
    if isinstance(T, bool) or not isinstance(T, int) or T <= 0:
        raise ConfigError(f"num_frames must be > 0 (an integer), got {cfg.get('num_frames')!r}")
    bg = list(background_color(cfg.get("background", [0.86, 0.86, 0.87])))
    ensure_writable_dir(out)  # fail before the expensive set-up
    # one capture at a time writes ``out`` (its temp-file sweep would remove a live run's files)
    with FolderLock(out, "moremouse-capture", "capture output folder"):
        return _capture(cfg, out, T, bg, on_frame)


def _capture(cfg: dict, out: os.PathLike, T: int, bg: list, on_frame) -> Dict[str, object]:
    cams = capture_cameras(cfg.get("calibration"), cfg.get("image_size"), cfg.get("calibration_size"),
                           bool(cfg.get("keep_distortion", True)))
    offset = _offset(cfg, cams)
    fps = float(cfg.get("fps", 100))
    body = build_from_cfg("body", cfg["body"])
    prior = build_from_cfg("pose_prior", cfg["pose_prior"], body=body, fps=fps)
    renderer = build_from_cfg("renderer", cfg["renderer"])
    settings = {k: cfg.get(k) for k in ("num_frames", "fps", "seed", "image_size", "calibration",
                                        "calibration_size", "keep_distortion", "background", "save_vertices",
                                        "body", "pose_prior", "renderer")}
    settings["arena_offset_mm"] = offset
    meta = {"num_frames": T, "fps": fps, "source": "synthetic", "body": dict(cfg["body"]),
            "pose_prior": dict(cfg["pose_prior"]), "mesh_key": body.mesh_key(), "arena_offset_mm": offset,
            "calibration": str(cfg.get("calibration")) if cfg.get("calibration") else "builtin:dannce_like",
            "mask_source": "rendered alpha of the body mesh", "background": bg,
            "distortion": "as calibrated" if cfg.get("keep_distortion", True) else "dropped"}
    mesh = {"faces": body.faces}
    if getattr(body, "uvs", None) is not None and getattr(body, "uv_faces", None) is not None:
        mesh.update(uvs=body.uvs, uv_faces=body.uv_faces)
    writer = CaptureWriter(out, cams, meta, settings, masks=True, params=True, mesh=mesh)
    stats: Dict[str, object] = {"out": str(writer.layout.root), "num_frames": T, "cameras": len(cams),
                                "width": cams.width, "height": cams.height}
    pending = writer.pending()
    if pending:
        torch.manual_seed(int(cfg.get("seed", 0)))
        # the whole sequence is sampled (deterministic in the seed) so resumed frames match
        poses = shift_poses(prior.sample_sequence(T), offset)
        stats.update(render_capture(writer, body, poses, renderer, bg, int(cfg.get("frames_per_call", 1)),
                                    bool(cfg.get("save_vertices", False)), bool(cfg.get("progress", True)),
                                    on_frame))
    else:
        stats.update(rendered=0, skipped=T)
    pv = dict(cfg.get("preview") or {})
    stats["preview"] = write_preview(CaptureSequence(writer.layout.root), **pv)
    log.info("capture: %s", stats)
    return stats


def default_out(cfg: dict) -> Path:
    """``out`` or <hydra run dir>/capture."""
    if cfg.get("out"):
        return Path(str(cfg["out"])).expanduser()
    return Path(str(cfg["paths"]["output_dir"])) / "capture"
