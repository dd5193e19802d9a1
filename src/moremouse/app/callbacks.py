"""The app's callbacks: plain functions of the widgets' values (no Gradio import), so tests call
them directly. :mod:`moremouse.app.ui` wires them to the page.

Session state (a dict, one per browser tab): ``root`` (this upload's folder under the work folder),
``input`` / ``kind`` (the staged ``input=``), ``out`` (the reconstruction folder of the last run),
``frames`` (its reconstructed frame names, in order), ``corner`` (the first click of a box).
"""

from __future__ import annotations

import logging
import queue
import threading
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Dict, Iterator, List, Optional, Sequence, Tuple

import numpy as np

from ..errors import ConfigError, InputError, MoReMouseError, one_line
from . import adapter as A

log = logging.getLogger("moremouse.app")

#: the checkpoint choice meaning moremouse.weights.DEFAULT
RELEASED = "released weights (moremouse_tiny)"
#: keypoints drawn by default in the trajectory plot
DEFAULT_TRACKS = ("nose", "neck", "body_middle", "tail_root")
#: app widgets -> reconstruct config keys
SETTING_KEYS = ("mesh.resolution", "views.resolution", "turntable", "stride", "max_frames", "device")


def error_line(exc: BaseException) -> str:
    return f"{type(exc).__name__}: {one_line(exc)}"


def status_error(text: str) -> str:
    return f"**Error:** {text}"


@dataclass
class RunUpdate:
    """What the page shows while and after a run (None = leave that widget as it is)."""

    status: str
    table: List[List[Any]]
    frames: List[str]
    frame: Optional["FrameView"] = None
    progress: Optional[Tuple[int, Optional[int]]] = None
    finished: bool = False
    tracks: Any = None
    run_downloads: List[str] = field(default_factory=list)


@dataclass
class FrameView:
    """One reconstructed frame as the page shows it."""

    name: str
    model: Optional[str]
    sheet: Optional[str]
    turntable: Optional[str]
    keypoints: Optional[str]
    downloads: List[str]
    info: str


class AppCallbacks:
    """Everything the page does. ``work`` is the folder every upload and run goes into;
    ``base`` the reconstruct settings (``configs/reconstruct.yaml`` with the command line's
    ``--set``); ``checkpoints`` extra checkpoint choices beside the released weights."""

    def __init__(self, work: Path, base: Optional[Dict[str, Any]] = None, checkpoints: Sequence[str] = (),
                 cache: Optional[A.NetworkCache] = None):
        self.work = Path(work).expanduser().resolve()
        self.work.mkdir(parents=True, exist_ok=True)
        self.base = base if base is not None else A.default_settings()
        self.checkpoints = [RELEASED, *[str(c) for c in checkpoints]]
        self.cache = cache or A.NetworkCache()
        self.stops: Dict[str, threading.Event] = {}

    # -- settings ----------------------------------------------------------------------------------
    def defaults(self) -> Dict[str, Any]:
        """Initial values of the settings widgets (from ``base``)."""
        b = self.base
        return {"mesh.resolution": b["mesh"]["resolution"], "views.resolution": b["views"]["resolution"],
                "turntable": bool(b["turntable"]), "stride": b["stride"], "max_frames": b["max_frames"] or 0,
                "device": b["device"]}

    @staticmethod
    def settings(mesh_res, views_res, turntable, stride, max_frames, device) -> Dict[str, Any]:
        """Widget values -> dotted reconstruct keys (0 / empty ``max_frames`` = every frame)."""
        def whole(v, name):
            try:
                f = float(v)
            except (TypeError, ValueError):
                raise ConfigError(f"{name} must be a whole number, got {v!r}") from None
            if not np.isfinite(f) or f != int(f):
                raise ConfigError(f"{name} must be a whole number, got {v!r}")
            return int(f)

        mf = None if max_frames in (None, "", 0) else whole(max_frames, "max frames")
        return {"mesh.resolution": whole(mesh_res, "mesh resolution"),
                "views.resolution": whole(views_res, "sheet tile size"), "turntable": bool(turntable),
                "stride": whole(stride, "every n-th frame"), "max_frames": mf or None, "device": str(device or "cpu")}

    def checkpoint(self, choice: Optional[str]) -> Optional[str]:
        """None for the released weights, else the path typed or chosen."""
        c = (choice or "").strip()
        return None if not c or c == RELEASED else c

    def config(self, state: Dict[str, Any], ckpt, mask, box, mask_file, calib, view, settings):
        if not state.get("input"):
            raise InputError("upload a photo, several frames, a .zip of frames or a video first")
        if isinstance(settings, (list, tuple)):  # the settings widgets' raw values
            settings = self.settings(*settings)
        return A.build_config(self.base, input=Path(state["input"]), ckpt_path=self.checkpoint(ckpt),
                              mask=mask or "auto", box=box, mask_file=_path(mask_file), calibration=_path(calib),
                              view=view, settings=settings)

    # -- upload and preview ------------------------------------------------------------------------
    def upload(self, files, state: Optional[Dict[str, Any]], ckpt, mask, box, mask_file, calib, view,
               settings) -> Tuple[Dict[str, Any], Optional[np.ndarray], str]:
        """Stage the uploaded files into a fresh folder of ``work``; -> (state, preview, status)."""
        state = {}
        if not files:
            return state, None, "Upload a photo, several frames, a .zip of frames or a video."
        root = self.work / f"{time.strftime('%Y%m%d-%H%M%S')}-{uuid.uuid4().hex[:6]}"
        try:
            staged = A.stage_upload(files if isinstance(files, (list, tuple)) else [files], root)
        except MoReMouseError as exc:
            return state, None, status_error(error_line(exc))
        state = {"root": str(root), "input": str(staged.path), "kind": staged.kind, "count": len(staged.names)}
        img, status = self.preview(state, ckpt, mask, box, mask_file, calib, view, settings)
        return state, img, status

    def preview(self, state, ckpt, mask, box, mask_file, calib, view, settings) -> Tuple[Optional[np.ndarray], str]:
        """The first frame with its mask overlaid (and the box, for ``box``); -> (image, status)."""
        state = state or {}
        if not state.get("input"):
            return None, "Upload a photo, several frames, a .zip of frames or a video."
        try:
            if mask == A.MASK_BOX and not A.parse_box(box):
                cfg = self.config(state, ckpt, A.MASK_AUTO, None, None, calib, view, settings)
                p = A.preview_mask(cfg, with_mask=False)
                if p.error:
                    return None, status_error(p.error)
                return p.rgb, "Click two opposite corners of the mouse on the preview to draw a box."
            cfg = self.config(state, ckpt, mask, box, mask_file, calib, view, settings)
        except MoReMouseError as exc:
            return None, status_error(error_line(exc))
        p = A.preview_mask(cfg)
        what = _what(state)
        if p.error:
            img = None if p.rgb is None else A.overlay(p.rgb)
            return img, status_error(p.error)
        b = A.parse_box(box) if mask == A.MASK_BOX else None
        area = float((p.mask > 0.5).mean())
        text = f"{what}: mask of {p.frame} from {p.source} covers {100 * area:.1f} % of the image. Press Reconstruct."
        if p.unreadable:
            text += (f" ({len(p.unreadable)} unreadable frame{'s' if len(p.unreadable) > 1 else ''} before it will "
                     f"fail: {p.unreadable[0]})")
        return A.overlay(p.rgb, p.mask, b), text

    def click(self, state, x: int, y: int, box: str) -> Tuple[Dict[str, Any], str, str]:
        """A click on the preview at pixel (x, y): the first click sets a corner, the second the
        opposite one; -> (state, box text, mask choice)."""
        state = dict(state or {})
        corner = state.pop("corner", None)
        if corner is None:
            state["corner"] = [int(x), int(y)]
            return state, box or "", A.MASK_BOX
        x0, y0 = corner
        return state, f"{min(x0, x)}, {min(y0, y)}, {max(x0, x)}, {max(y0, y)}", A.MASK_BOX

    def calibration(self, calib) -> Tuple[List[str], Optional[str], str]:
        """Camera names of an uploaded cameras.json; -> (choices, first, status)."""
        path = _path(calib)
        if not path:
            return [], None, "No calibration: the photo's camera is placed on the training sphere."
        try:
            names = A.calibration_views(path)
        except MoReMouseError as exc:
            return [], None, status_error(error_line(exc))
        return names, (names[0] if names else None), f"Calibration with {len(names)} cameras: choose the photo's view."

    # -- the run -----------------------------------------------------------------------------------
    def stop(self, state) -> str:
        ev = self.stops.get((state or {}).get("root", ""))
        if ev is None:
            return "Nothing is running."
        ev.set()
        return "Stopping after the current frame ..."

    def run(self, state, ckpt, mask, box, mask_file, calib, view, settings,
            colour: str = "RGB") -> Iterator[RunUpdate]:
        """Reconstruct every frame (``moremouse.reconstruct.runner.Run`` in a worker thread); yields
        a :class:`RunUpdate` after every frame (showing the newest one, its mesh in ``colour``) and
        at the end (showing the first). User errors end it with one line."""
        state = state if state is not None else {}
        try:
            cfg = self.config(state, ckpt, mask, box, mask_file, calib, view, settings)
        except MoReMouseError as exc:
            yield RunUpdate(status_error(error_line(exc)), [], [], finished=True)
            return
        root = Path(state["root"])
        cfg.out = str(root / f"reconstruct-{A.settings_key(cfg)}")
        state["out"], state["frames"] = cfg.out, []
        ev = self.stops[state["root"]] = threading.Event()
        q: "queue.Queue[Tuple[str, Any]]" = queue.Queue()

        def work():
            try:
                net = self.cache.get(cfg.ckpt_path, cfg.device)
                q.put(("done", A.reconstruct(cfg, net, on_frame=lambda r, i, n: q.put(("frame", (r, i, n))), stop=ev)))
            except MoReMouseError as exc:
                q.put(("error", error_line(exc)))
            except Exception as exc:  # a bug: logged with its traceback, one line on the page
                log.exception("reconstruction failed")
                q.put(("error", f"unexpected {error_line(exc)} (traceback in the server log)"))

        worker = threading.Thread(target=work, name="moremouse-app-run", daemon=True)
        worker.start()
        records: List[Dict[str, Any]] = []
        yield RunUpdate(f"Reconstructing {_what(state)} into `{cfg.out}` ...", [], [], progress=(0, None))
        try:
            while True:
                kind, payload = q.get()
                if kind == "frame":
                    rec, done, total = payload
                    records.append(rec)
                    frames = [r["name"] for r in records if r["status"] in ("ok", "skipped")]
                    state["frames"] = frames
                    shown = rec["status"] in ("ok", "skipped")
                    view_ = self.frame_view(state, len(frames) - 1, colour) if shown else None
                    yield RunUpdate(_progress_line(records, total), _table(records), frames, view_, (done, total))
                elif kind == "error":
                    yield RunUpdate(status_error(payload), _table(records), state["frames"], finished=True)
                    return
                else:
                    yield self._finished(state, payload, records, colour)
                    return
        finally:
            ev.set()  # the page went away or the run ended: a worker still running stops after its frame
            self.stops.pop(state["root"], None)

    def _finished(self, state, summary, records, colour: str = "RGB") -> RunUpdate:
        out = Path(summary["out"])
        records = A.read_frames_json(out) or records
        frames = [r["name"] for r in records if r["status"] in ("ok", "skipped")]
        state["frames"] = frames
        lines = [f"{'Stopped' if summary.get('stopped') else 'Done'}: {summary['ok']} reconstructed, "
                 f"{summary['skipped']} already complete, {summary['failed']} failed of {summary['total']} "
                 f"frame{'s' if summary['total'] != 1 else ''}."]
        lines += [f"- failed **{f['name']}**: {f['reason']}" for f in summary["failed_frames"]]
        if summary["exit_code"]:
            lines[0] = status_error(lines[0])
        view_ = self.frame_view(state, 0, colour) if frames else None
        downloads = [str(p) for p in A.run_files(out)]
        if frames:
            downloads.append(str(A.zip_outputs(out, Path(state["root"]) / f"{out.name}.zip")))
        return RunUpdate("\n".join(lines), _table(records), frames, view_, finished=True,
                         tracks=self.tracks(state, False), run_downloads=downloads)

    # -- keypoint trajectories ---------------------------------------------------------------------
    @staticmethod
    def tracks(state, smoothed: bool) -> Optional[Dict[str, Any]]:
        """The last run's keypoint tracks (``keypoints.csv``, or ``keypoints_smoothed.csv``), or None."""
        state = state or {}
        if not state.get("out"):
            return None
        return A.keypoint_tracks(Path(state["out"]), state.get("frames") or [], smoothed=bool(smoothed))

    @staticmethod
    def trajectories(tracks, axis: str, picked: Optional[Sequence[str]]):
        """(table for the line plot or None, keypoint names, the ones drawn, a note) of ``tracks``."""
        if tracks is None:
            return None, [], [], ("No keypoint trajectories in this output: they appear when the reconstruction "
                                  "writes keypoints.csv.")
        names = list(tracks["tracks"])
        picked = ([k for k in (picked or []) if k in names] or [k for k in DEFAULT_TRACKS if k in names]
                  or names[:4])
        units = " (pixels)" if axis in "uv" else (f" ({tracks['units']})" if tracks.get("units") else "")
        if axis not in tracks["axes"]:
            return None, names, picked, f"{tracks['file']} has no {axis} column."
        return (A.tracks_table(tracks, axis, picked), names, picked,
                f"{axis}{units} of {len(picked)} of {len(names)} keypoints over {len(tracks['frames'])} frames, "
                f"from {tracks['file']}.")

    # -- showing a frame ---------------------------------------------------------------------------
    def frame_view(self, state, index, colour: str) -> Optional[FrameView]:
        """Frame ``index`` of the last run, its mesh in ``colour`` (``RGB`` or ``embedding``)."""
        frames = (state or {}).get("frames") or []
        if not frames:
            return None
        i = int(np.clip(int(index or 0), 0, len(frames) - 1))
        out = Path(state["out"])
        f = A.frame_files(out, frames[i])
        model = f.glb
        note = ""
        if f.glb is not None and str(colour).lower().startswith("emb"):
            dest = Path(state["root"]) / "viewer" / out.name / f"{f.name}_embedding.glb"
            if not dest.is_file():
                dest = A.embedding_glb(f.glb, dest)
            if dest is None:
                note = " (this network has no embedding channels: RGB shown)"
            else:
                model = dest
        m = f.record.get("mesh", {})
        t = f.record.get("timings", {})
        info = (f"**{f.name}** ({i + 1} of {len(frames)}): {m.get('method', '?')} mesh, {m.get('vertices', '?')} "
                f"vertices, {m.get('faces', '?')} faces; {t.get('total', 0):.1f} s; mask from "
                f"{f.record.get('mask_source', '?')}{note}")
        turntable = f.turntable_gif
        return FrameView(f.name, _s(model), _s(f.sheet), _s(turntable), _s(f.keypoints_png),
                         [str(p) for p in f.downloads], info)


def _s(p: Optional[Path]) -> Optional[str]:
    return None if p is None else str(p)


def _path(f) -> Optional[str]:
    """A Gradio file value (path string, or an object with ``.name``) -> its path."""
    if f is None or f == "":
        return None
    if isinstance(f, (list, tuple)):
        return _path(f[0]) if f else None
    return A.upload_path(f)


def _what(state) -> str:
    kind, n = state.get("kind"), state.get("count", 1)
    return {"image": "one photo", "folder": f"{n} frames", "video": "a video"}.get(kind, "the input")


def _table(records: List[Dict[str, Any]]) -> List[List[Any]]:
    return [[r.get("name"), r.get("status"), r.get("reason") or "",
             round(float((r.get("timings") or {}).get("total", 0)), 2)] for r in records]


def _progress_line(records: List[Dict[str, Any]], total: Optional[int]) -> str:
    count = {s: sum(r["status"] == s for r in records) for s in ("ok", "failed", "skipped")}
    of = f" of {total}" if total else ""
    line = (f"Reconstructing: {len(records)}{of} frames ({count['ok']} reconstructed, {count['skipped']} already "
            f"complete, {count['failed']} failed)")
    last = records[-1] if records else None
    if last is not None and last["status"] == "failed":
        line += f"\n- failed **{last['name']}**: {last['reason']}"
    return line


__all__ = ["AppCallbacks", "RunUpdate", "FrameView", "RELEASED", "DEFAULT_TRACKS", "SETTING_KEYS"]
