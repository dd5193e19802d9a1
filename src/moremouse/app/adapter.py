"""What the browser app needs from :mod:`moremouse.reconstruct`, on top of its public pieces (no
Gradio here, so every function is testable on its own).

The app runs the library's own code path: :class:`moremouse.reconstruct.config.ReconstructConfig`
built from ``configs/reconstruct.yaml``, :class:`moremouse.reconstruct.runner.Run` (the same run as
``moremouse-reconstruct``: resumable, failure-isolated, ``frames.json``), and
:class:`moremouse.reconstruct.masks.MaskSource` for the mask preview. What the library does not
have yet, and lives here until it moves there:

* :func:`stage_upload`: browser uploads (one photo, several frames, a ``.zip`` of frames, one video)
  -> one ``input=`` path;
* :func:`build_config`: the app's choices -> a checked ``ReconstructConfig``;
* :func:`preview_mask`: the first frame's mask exactly as the run will compute it;
* :func:`reconstruct`: a :class:`Run` that reports every frame as it finishes and can be stopped
  between frames;
* :func:`calibration_views`: the camera names of a ``cameras.json``;
* :func:`frame_files` / :func:`run_files` / :func:`embedding_glb` / :func:`keypoint_tracks`: what a
  finished output folder holds, for display and download (keypoint files are shown whenever a frame
  or run folder holds them).
"""

from __future__ import annotations

import csv
import hashlib
import json
import logging
import os
import re
import shutil
import threading
import zipfile
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath
from typing import Any, Callable, Dict, Iterable, List, Optional, Sequence, Tuple

import numpy as np

from ..errors import ConfigError, InputError, MoReMouseError, one_line
from ..reconstruct.inputs import IMAGE_EXTS, VIDEO_EXTS

log = logging.getLogger("moremouse.app")

#: uploads: at most this many frames out of one zip, and this many bytes once unpacked
ZIP_MAX_MEMBERS = 20000
ZIP_MAX_BYTES = 8 << 30
#: mask choices besides the registered segmenter keys
MASK_AUTO, MASK_BOX, MASK_FILE = "auto", "box", "file"
#: files of a frame folder offered for download, in this order (others matching KEYPOINT_GLOBS follow)
FRAME_DOWNLOADS = ("mesh.glb", "mesh.obj", "mesh.ply", "views.png", "turntable.gif", "turntable.mp4", "mask.png",
                   "input.png", "frame.json")
#: keypoint outputs (keypoints.csv / .png, keypoints_dannce.mat, keypoints.slp, ...) wherever they appear
KEYPOINT_GLOBS = ("keypoints*.csv", "keypoints*.mat", "keypoints*.slp", "keypoints*.json", "keypoints*.h5")


# -- uploads ---------------------------------------------------------------------------------------
@dataclass
class Staged:
    """An upload copied into ``root``: ``path`` is the ``input=`` of the run (an image, a folder of
    images or a video), ``kind`` its kind, ``names`` the frame files it holds."""

    root: Path
    path: Path
    kind: str
    names: List[str] = field(default_factory=list)


def _kind(name: str) -> str:
    ext = Path(name).suffix.lower()
    if ext in IMAGE_EXTS:
        return "image"
    if ext in VIDEO_EXTS:
        return "video"
    if ext == ".zip":
        return "zip"
    return "other"


def safe_name(name: str) -> str:
    """A file name without folders or characters outside letters, digits, ``.``, ``-``, ``_``."""
    base = Path(str(name).replace("\\", "/")).name
    base = re.sub(r"[^\w.-]+", "_", base).strip("._") or "upload"
    return base


def _unzip_images(archive: Path, dest: Path) -> List[str]:
    """Extract the images of ``archive`` flat into ``dest`` (folders joined into the name with
    ``_``; no member can land outside ``dest``); returns their names."""
    try:
        zf = zipfile.ZipFile(archive)
    except (zipfile.BadZipFile, OSError) as exc:
        raise InputError(f"cannot read {archive.name} as a zip archive: {one_line(exc)}") from None
    with zf:
        members = [m for m in zf.infolist() if not m.is_dir() and _kind(m.filename) == "image"  # no hidden
                   and not any(part.startswith((".", "__MACOSX")) for part in PurePosixPath(m.filename).parts)]
        if not members:
            raise InputError(f"{archive.name} holds no images ({', '.join(IMAGE_EXTS)})")
        if len(members) > ZIP_MAX_MEMBERS:
            raise InputError(f"{archive.name} holds {len(members)} images; at most {ZIP_MAX_MEMBERS} per upload")
        size = sum(m.file_size for m in members)
        if size > ZIP_MAX_BYTES:
            raise InputError(f"{archive.name} unpacks to {size / 2**30:.1f} GiB of images; at most "
                             f"{ZIP_MAX_BYTES / 2**30:.0f} GiB per upload")
        dest.mkdir(parents=True, exist_ok=True)
        names: List[str] = []
        for m in sorted(members, key=lambda m: m.filename):
            parts = [safe_name(p) for p in PurePosixPath(m.filename.replace("\\", "/")).parts if p.strip("/")]
            name = "_".join(parts)
            if name in names:
                raise InputError(f"{archive.name}: two images would both be named {name}")
            try:
                with zf.open(m) as src, open(dest / name, "wb") as dst:
                    shutil.copyfileobj(src, dst)
            except (zipfile.BadZipFile, OSError, EOFError) as exc:
                raise InputError(f"cannot extract {m.filename} from {archive.name}: {one_line(exc)}") from None
            names.append(name)
    return names


def upload_path(f: Any) -> str:
    """The server-side path of an uploaded file: a path, or a file object's ``path`` / ``name``."""
    if isinstance(f, (str, os.PathLike)):
        return os.fspath(f)
    return str(getattr(f, "path", None) or getattr(f, "name"))


def stage_upload(files: Sequence[Any], root: Path) -> Staged:
    """Copy uploaded ``files`` (paths) into ``root/input``: one image -> that image; several images
    or one ``.zip`` of images -> a folder of frames; one video -> that video. InputError (one line)
    for anything else (nothing uploaded, a file of another type, a video beside other files)."""
    paths = [Path(upload_path(f)) for f in (files or []) if f]
    if not paths:
        raise InputError("upload a photo, several frames, a .zip of frames or a video")
    kinds = [_kind(p.name) for p in paths]
    for p, k in zip(paths, kinds):
        if k == "other":
            raise InputError(f"{p.name}: not an image ({', '.join(IMAGE_EXTS)}), a video "
                             f"({', '.join(VIDEO_EXTS)}) nor a .zip of images")
        if not p.is_file():
            raise InputError(f"upload {p.name} is missing on the server (upload it again)")
    if len(paths) > 1 and any(k != "image" for k in kinds):
        raise InputError("upload one video, one .zip, or any number of images, not a mix")
    root = Path(root)
    inp = root / "input"
    if inp.exists():
        shutil.rmtree(inp)
    inp.mkdir(parents=True)
    if kinds[0] == "zip":
        folder = inp / "frames"
        return Staged(root, folder, "folder", _unzip_images(paths[0], folder))
    if len(paths) == 1:
        dst = inp / safe_name(paths[0].name)
        shutil.copyfile(paths[0], dst)
        return Staged(root, dst, kinds[0], [dst.name])
    folder = inp / "frames"
    folder.mkdir()
    names = []
    for p in paths:
        name = safe_name(p.name)
        if name in names:
            raise InputError(f"two uploaded images are both named {name}")
        shutil.copyfile(p, folder / name)
        names.append(name)
    return Staged(root, folder, "folder", sorted(names))


# -- settings --------------------------------------------------------------------------------------
def default_settings(overrides: Sequence[str] = ()) -> Dict[str, Any]:
    """``configs/reconstruct.yaml`` as a plain dict (Hydra's own keys dropped) with dotted
    ``KEY=VALUE`` overrides applied; checked by building a :class:`ReconstructConfig` (one-line
    ConfigError for an unknown key or a value out of range)."""
    from omegaconf import OmegaConf
    from omegaconf.errors import OmegaConfBaseException

    from .. import configs
    from ..reconstruct.config import ReconstructConfig
    from ..utils.config import plain_dict

    cfg = OmegaConf.load(Path(configs.__file__).resolve().parent / "reconstruct.yaml")
    for key in ("defaults", *ReconstructConfig.HYDRA_KEYS):
        cfg.pop(key, None)
    for item in overrides:
        if "=" not in str(item):
            raise ConfigError(f"--set expects KEY=VALUE (e.g. mesh.resolution=64), got {item!r}")
    try:
        cfg = OmegaConf.merge(cfg, OmegaConf.from_dotlist([str(o) for o in overrides]))
    except OmegaConfBaseException as exc:
        raise ConfigError(f"bad --set value: {one_line(exc)}") from None
    d = plain_dict(cfg)
    ReconstructConfig.from_any(d)  # refuses unknown keys and values out of range, in one line
    return d


def parse_box(text: Optional[str]) -> Optional[List[int]]:
    """``"x0, y0, x1, y1"`` (pixels) -> [x0, y0, x1, y1] with x0 < x1 and y0 < y1; None for empty."""
    if text is None or not str(text).strip():
        return None
    parts = [p for p in re.split(r"[\s,;]+", str(text).strip().strip("[]()")) if p]
    try:
        vals = [int(round(float(p))) for p in parts]
    except ValueError:
        vals = []
    if len(vals) != 4:
        raise ConfigError(f"a box is four pixel numbers x0, y0, x1, y1, got {text!r}")
    x0, y0, x1, y1 = vals
    x0, x1 = sorted((x0, x1))
    y0, y1 = sorted((y0, y1))
    if x1 - x0 < 2 or y1 - y0 < 2:
        raise ConfigError(f"the box {text!r} is empty: draw it with two clicks at opposite corners")
    return [x0, y0, x1, y1]


def build_config(base: Dict[str, Any], *, input: Path, out: Optional[Path] = None, ckpt_path: Optional[str] = None,
                 mask: str = MASK_AUTO, box: Optional[str] = None, mask_file: Optional[str] = None,
                 calibration: Optional[str] = None, view: Optional[str] = None,
                 settings: Optional[Dict[str, Any]] = None):
    """The :class:`ReconstructConfig` of one app run.

    ``mask``: ``auto`` (the image's alpha, else the default segmenter of the input kind), a
    segmenter key (``moremouse-list segmenter``), ``box`` (GrabCut's rectangle mode on ``box``) or
    ``file`` (``mask_file`` for every frame). ``settings``: dotted keys over ``base`` (e.g.
    ``{"mesh.resolution": 64, "turntable": True}``); ``ckpt_path`` None = the released weights."""
    import copy

    from ..reconstruct.config import ReconstructConfig
    from ..registry import REGISTRY

    d = copy.deepcopy(base)
    for key, value in (settings or {}).items():
        node = d
        *parents, leaf = key.split(".")
        for p in parents:
            node = node.setdefault(p, {})
        node[leaf] = value
    d["segmenter"] = dict(d.get("segmenter") or {})
    d["segmenter"]["options"] = dict(d["segmenter"].get("options") or {})
    if mask == MASK_AUTO:
        d["mask"] = None
    elif mask == MASK_BOX:
        b = parse_box(box)
        if b is None:
            raise ConfigError("mask 'box': draw a box on the preview (two clicks) or type x0, y0, x1, y1")
        d["mask"] = "grabcut"
        d["segmenter"]["options"]["box"] = b
    elif mask == MASK_FILE:
        if not mask_file:
            raise ConfigError("mask 'file': upload a mask image (white = the mouse)")
        d["mask"] = str(mask_file)
    elif mask in REGISTRY.keys("segmenter"):
        d["mask"] = mask
    else:
        raise ConfigError(f"unknown mask choice {mask!r}; choose auto, box, file or one of "
                          f"{', '.join(REGISTRY.keys('segmenter'))}")
    if calibration:
        if not view:
            raise ConfigError("a calibration needs the camera's name (view)")
        d.setdefault("camera", {})
        d["camera"] = {**d["camera"], "calibration": str(calibration), "view": str(view)}
    d.update(input=str(input), out=None if out is None else str(out), progress=False,
             ckpt_path=str(ckpt_path) if ckpt_path else released_weights())
    return ReconstructConfig.from_any(d)


def released_weights() -> str:
    """Path of the default released weights (sha256-checked)."""
    from ..weights import released_checkpoint

    return str(released_checkpoint())


def settings_key(cfg) -> str:
    """12 hex digits naming a config's outputs: same checkpoint, input and output settings ->
    same folder (a rerun resumes there), anything else -> another folder."""
    record = {"ckpt": str(Path(cfg.ckpt_path).resolve()), "input": str(Path(cfg.input).resolve()),
              "settings": cfg.output_settings()}
    return hashlib.sha256(json.dumps(record, sort_keys=True, default=str).encode()).hexdigest()[:12]


def calibration_views(path: str) -> List[str]:
    """Camera names of a ``cameras.json`` (the capture layout's or DANNCE's); one line when it is not one."""
    from ..cameras import Cameras
    from ..cameras.readers import read_dannce_json

    try:
        d = json.loads(Path(path).read_text())
        first = (d.get("cameras") or [{}])[0] if isinstance(d, dict) else {}
        cams = read_dannce_json(path) if isinstance(first, dict) and "K_matlab" in first else Cameras.load(path)
    except MoReMouseError:
        raise
    except Exception as exc:  # any reader failure is the file's fault
        raise InputError(f"{Path(path).name} is not a cameras.json (capture layout or DANNCE): "
                         f"{one_line(exc)}") from None
    return list(cams.names)


# -- mask preview ----------------------------------------------------------------------------------
@dataclass
class Preview:
    """The first frame of an input: ``rgb`` (H,W,3) uint8, its ``mask`` (H,W) float32 (None when it
    could not be made: ``error``), where the mask came from, the frame's name."""

    rgb: Optional[np.ndarray]
    mask: Optional[np.ndarray]
    source: str
    frame: str
    error: Optional[str] = None
    unreadable: List[str] = field(default_factory=list)  # "name: reason" of frames before it that failed


#: the preview reads at most this many frames looking for a readable one
PREVIEW_TRIES = 50


class _Unreadable(InputError):
    """No frame of the input could be read (its message: the first frame's ``name: reason``)."""


def preview_mask(cfg, with_mask: bool = True) -> Preview:
    """The first frame of ``cfg.input`` and the mask the run will use for it (the same
    :class:`MaskSource`, so a background model is fitted over the whole input first; none with
    ``with_mask`` False). Unreadable frames are passed over (listed in ``unreadable``, as the run
    will record them as failed). Errors come back in ``error`` as one line; the image alone comes back
    when only the mask failed."""
    from ..reconstruct.inputs import InputSet
    from ..reconstruct.masks import MaskSource

    rgb, name, unreadable = None, "", []
    try:
        inputs = InputSet(cfg.input, cfg.pattern, cfg.stride, cfg.max_frames)
        fr = alpha = None
        for fr in inputs:  # the first readable frame (the run records the others as failed)
            try:
                rgb, alpha = fr.load()
                break
            except InputError as exc:
                unreadable.append(f"{fr.name}: {type(exc).__name__}: {one_line(exc)}")
                if len(unreadable) >= PREVIEW_TRIES:
                    break
        if rgb is None:
            raise InputError(f"{cfg.input} gave no frames") if not unreadable else _Unreadable(unreadable[0])
        name = fr.name
        if not with_mask:
            return Preview(rgb, None, "", name, unreadable=unreadable)
        masks = MaskSource(cfg.mask, inputs, cfg.segmenter)
        masks.prepare()
        mask, src = masks.mask_for(fr, rgb, alpha)
        return Preview(rgb, mask, src, name, unreadable=unreadable)
    except _Unreadable as exc:
        return Preview(None, None, "", "", str(exc).split(": ", 1)[1], unreadable)
    except MoReMouseError as exc:
        return Preview(rgb, None, "", name, f"{type(exc).__name__}: {one_line(exc)}", unreadable)


def overlay(rgb: np.ndarray, mask: Optional[np.ndarray] = None, box: Optional[Sequence[int]] = None,
            colour: Tuple[int, int, int] = (255, 40, 40), alpha: float = 0.45) -> np.ndarray:
    """(H,W,3) uint8: ``rgb`` with ``mask`` (> 0.5) tinted in ``colour``, its outline solid, and
    ``box`` drawn in yellow."""
    out = np.array(rgb, dtype=np.float32)
    if mask is not None:
        m = np.asarray(mask) > 0.5
        out[m] = (1 - alpha) * out[m] + alpha * np.asarray(colour, np.float32)
        inner = m.copy()
        inner[1:] &= m[:-1]
        inner[:-1] &= m[1:]
        inner[:, 1:] &= m[:, :-1]
        inner[:, :-1] &= m[:, 1:]
        out[m & ~inner] = colour
    img = np.clip(out + 0.5, 0, 255).astype(np.uint8)
    if box is not None:
        h, w = img.shape[:2]
        x0, y0, x1, y1 = (int(v) for v in box)
        x0, x1 = max(0, min(w - 1, x0)), max(0, min(w - 1, x1))
        y0, y1 = max(0, min(h - 1, y0)), max(0, min(h - 1, y1))
        t = max(1, round(min(h, w) / 200))
        yellow = np.array([255, 220, 0], np.uint8)
        img[y0:y0 + t, x0:x1 + 1] = yellow
        img[max(y1 - t + 1, 0):y1 + 1, x0:x1 + 1] = yellow
        img[y0:y1 + 1, x0:x0 + t] = yellow
        img[y0:y1 + 1, max(x1 - t + 1, 0):x1 + 1] = yellow
    return img


# -- the run ---------------------------------------------------------------------------------------
class Stopped(KeyboardInterrupt):
    """Raised between frames when the app asks a run to stop (the runner lets interrupts through,
    releases the folder's lock, and keeps every finished frame)."""


class NetworkCache:
    """Loaded networks by (checkpoint path, modification time, device): a second run with the same
    checkpoint does not load it again."""

    def __init__(self, size: int = 2):
        self.size, self.nets, self.lock = size, {}, threading.Lock()

    def get(self, ckpt_path: str, device: str):
        from ..evaluation.real_frame import load_checkpoint_network

        p = Path(ckpt_path)
        key = (str(p.resolve()), p.stat().st_mtime_ns if p.is_file() else 0, str(device))
        with self.lock:
            if key not in self.nets:
                net = load_checkpoint_network(str(ckpt_path))  # missing / damaged: one-line error
                while len(self.nets) >= self.size:
                    self.nets.pop(next(iter(self.nets)))
                self.nets[key] = net
            return self.nets[key]


def reconstruct(cfg, net: Any = None, on_frame: Optional[Callable[[Dict[str, Any], int, Optional[int]], None]] = None,
                stop: Optional[threading.Event] = None) -> Dict[str, Any]:
    """``moremouse-reconstruct``'s run of ``cfg`` (:class:`moremouse.reconstruct.runner.Run`) with
    ``on_frame(record, done, total)`` after every frame and ``stop`` checked before each. Returns the
    runner's summary (``ok`` / ``failed`` / ``skipped`` counts, failed frames with reasons,
    ``exit_code``); with ``stopped: True`` when ``stop`` ended it early. A user error before any
    frame (bad checkpoint, an ``out`` of another run, ...) raises its one-line MoReMouseError."""
    from ..reconstruct.runner import Run
    from ..reconstruct.runs import frames_summary

    class ReportingRun(Run):
        def frame(self, fr):
            if stop is not None and stop.is_set():
                raise Stopped()
            rec = super().frame(fr)
            if on_frame is not None:
                on_frame(rec, len(self.records) + 1, self.inputs.total)
            return rec

    run = ReportingRun(cfg, net)
    try:
        return run()
    except Stopped:
        summary = frames_summary(run.records)
        summary.update(out=str(run.out), resumed=False, stopped=True,
                       exit_code=1 if summary["ok"] + summary["skipped"] == 0 else 0)
        return summary


# -- what an output folder holds -------------------------------------------------------------------
def read_frames_json(out: Path) -> List[Dict[str, Any]]:
    """The frame records of ``out/frames.json`` ([] when there is none yet)."""
    try:
        return list(json.loads((Path(out) / "frames.json").read_text()).get("frames", []))
    except (OSError, ValueError):
        return []


def _keypoint_files(folder: Path) -> List[Path]:
    found: List[Path] = []
    for pattern in KEYPOINT_GLOBS:
        found += [p for p in sorted(folder.glob(pattern)) if p.is_file() and p not in found]
    return found


@dataclass
class FrameFiles:
    """A finished frame's files (None where absent)."""

    name: str
    folder: Path
    glb: Optional[Path]
    sheet: Optional[Path]
    turntable_gif: Optional[Path]
    turntable_mp4: Optional[Path]
    keypoints_png: Optional[Path]
    downloads: List[Path]
    record: Dict[str, Any]


def frame_files(out: Path, name: str) -> FrameFiles:
    """What ``out/<name>/`` holds: mesh, sheet, turntable, keypoint files (any that are there),
    the frame record; ``downloads`` lists them in :data:`FRAME_DOWNLOADS` order, keypoint files next."""
    folder = Path(out) / name
    get = lambda n: (folder / n) if (folder / n).is_file() else None  # noqa: E731
    try:
        record = json.loads((folder / "frame.json").read_text())
    except (OSError, ValueError):
        record = {}
    downloads = [folder / n for n in FRAME_DOWNLOADS if (folder / n).is_file()]
    kp_png = next((p for p in sorted(folder.glob("keypoints*.png")) if p.is_file()), None)
    downloads += _keypoint_files(folder) + ([kp_png] if kp_png else [])
    return FrameFiles(name, folder, get("mesh.glb"), get("views.png"), get("turntable.gif"), get("turntable.mp4"),
                      kp_png, downloads, record)


def run_files(out: Path) -> List[Path]:
    """Run-level downloads of ``out``: ``frames.json``, ``run.json`` and any keypoint files."""
    out = Path(out)
    files = [out / n for n in ("frames.json", "run.json") if (out / n).is_file()]
    return files + _keypoint_files(out)


def zip_outputs(out: Path, dest: Path) -> Path:
    """Every finished file of ``out`` (not its lock, nor partial frame folders) in one zip ``dest``."""
    from ..utils.paths import atomic_path

    out = Path(out)
    with atomic_path(Path(dest), suffix=".zip") as tmp:
        with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as zf:
            for p in sorted(out.rglob("*")):
                rel = p.relative_to(out)
                if p.is_file() and not any(part.startswith(".") for part in rel.parts):
                    zf.write(p, str(rel))
    return Path(dest)


def embedding_glb(glb: Path, dest: Path) -> Optional[Path]:
    """A copy of ``glb`` coloured by its first 3 embedding channels (``_EMBEDDING``, in [0,1]; one
    channel repeated when E < 3), with the same node transform; None when it has no embedding."""
    import trimesh

    from ..reconstruct.mesh import Z_UP_TO_Y_UP
    from ..utils.paths import atomic_path

    scene = trimesh.load(str(glb), process=False)
    geoms = list(scene.geometry.values()) if isinstance(scene, trimesh.Scene) else [scene]
    if not geoms or "_EMBEDDING" not in geoms[0].vertex_attributes:
        return None
    g = geoms[0]
    emb = np.asarray(g.vertex_attributes["_EMBEDDING"], np.float32)
    emb = emb.reshape(len(g.vertices), -1)
    if emb.shape[1] < 3:
        emb = np.concatenate([emb] + [emb[:, -1:]] * (3 - emb.shape[1]), 1)
    rgba = np.concatenate([(np.clip(emb[:, :3], 0, 1) * 255 + 0.5).astype(np.uint8),
                           np.full((len(emb), 1), 255, np.uint8)], 1)
    mesh = trimesh.Trimesh(g.vertices, g.faces, vertex_colors=rgba, process=False, validate=False)
    out = trimesh.Scene()
    out.add_geometry(mesh, geom_name="mouse", node_name="mouse", transform=Z_UP_TO_Y_UP)
    Path(dest).parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(Path(dest), suffix=".glb") as tmp:
        Path(tmp).write_bytes(out.export(file_type="glb"))
    return Path(dest)


# -- keypoints -------------------------------------------------------------------------------------
#: columns naming the frame of a row (a run's keypoints.csv: ``frame``, the frame's name) and the keypoint
_FRAME_COLS = ("frame", "frame_name", "frame_index", "frame_idx", "sample_id", "time")
_KP_COLS = ("name", "keypoint", "joint", "bodypart", "body_part", "node", "label")
#: coordinates a trajectory can be drawn of: x, y, z (mm or scene units) and u, v (pixels of the photo)
AXES = ("x", "y", "z", "u", "v")


def _num(v: Any) -> float:
    try:
        return float(v)
    except (TypeError, ValueError):
        return float("nan")


def read_keypoints_csv(path: Path) -> Dict[str, Any]:
    """Keypoint tracks of one CSV: ``{"frames": [frame labels], "axes": [coordinates present],
    "units": str or None, "tracks": {keypoint: (N, len(axes)) float array}}``.

    Reads the layout of ``moremouse-reconstruct``'s keypoint files (docs/reconstruct.md): a run's
    ``keypoints.csv`` (``frame, index, name, x, y, z, u, v, visible, units``, one row per frame and
    keypoint) or a frame's (``name, x, y, z, u, v, visible, units``: one frame); also a wide table
    (one row per frame, columns ``<keypoint>_x``, ``<keypoint>_y``, ...). Empty cells are NaN.
    InputError (one line) for anything else."""
    try:
        with open(path, newline="") as f:
            rows = list(csv.DictReader(f))
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise InputError(f"cannot read {Path(path).name}: {one_line(exc)}") from None
    if not rows:
        raise InputError(f"{Path(path).name} has no rows")
    cols = [c for c in rows[0].keys() if c is not None]
    low = {c.strip().lower(): c for c in cols}
    frame_col = next((low[c] for c in _FRAME_COLS if c in low), None)
    kp_col = next((low[c] for c in _KP_COLS if c in low and low[c] != frame_col), None)
    axes = [a for a in AXES if a in low]
    units = None
    if "units" in low:
        units = next((str(r[low["units"]]) for r in rows if r.get(low["units"])), None)
    if kp_col is not None and {"x", "y"} <= set(axes):  # long: one row per (frame, keypoint)
        frames: List[str] = []
        tracks: Dict[str, Dict[str, List[float]]] = {}
        for r in rows:
            fr = str(r.get(frame_col, "")) if frame_col else "0"
            if fr not in frames:
                frames.append(fr)
            tracks.setdefault(str(r[kp_col]), {})[fr] = [_num(r[low[a]]) for a in axes]
        nan = [float("nan")] * len(axes)
        arr = {k: np.array([v.get(f, nan) for f in frames], np.float64).reshape(len(frames), len(axes))
               for k, v in tracks.items()}
        return {"frames": frames, "axes": axes, "units": units, "tracks": arr}
    wide: Dict[str, Dict[str, str]] = {}
    for c in cols:
        m = re.match(r"^(.*?)[_.\s]([xyzuv])$", c.strip(), re.I)
        if m and m.group(1):
            wide.setdefault(m.group(1), {})[m.group(2).lower()] = c
    wide = {k: v for k, v in wide.items() if "x" in v and "y" in v}
    if not wide:
        raise InputError(f"{Path(path).name}: no keypoint columns (name, x, y[, z] columns, or "
                         "<keypoint>_x, <keypoint>_y[, <keypoint>_z] columns)")
    axes = [a for a in AXES if all(a in v for v in wide.values())]
    frames = [str(r.get(frame_col, i)) if frame_col else str(i) for i, r in enumerate(rows)]
    arr = {k: np.array([[_num(r[v[a]]) for a in axes] for r in rows], np.float64) for k, v in wide.items()}
    return {"frames": frames, "axes": axes, "units": units, "tracks": arr}


def keypoint_tracks(out: Path, frames: Iterable[str], smoothed: bool = False) -> Optional[Dict[str, Any]]:
    """Keypoint trajectories of a run folder: its ``keypoints.csv`` (``keypoints_smoothed.csv`` with
    ``smoothed``, when there is one), else the ``keypoints.csv`` of each frame folder of ``frames``
    in that order (one row per frame). None when there is no readable keypoint CSV."""
    out = Path(out)
    for name in (("keypoints_smoothed.csv",) if smoothed else ()) + ("keypoints.csv",):
        if (out / name).is_file():
            try:
                return {**read_keypoints_csv(out / name), "file": name}
            except InputError as exc:
                log.warning("%s", one_line(exc))
                return None
    labels: List[str] = []
    per: List[Dict[str, Any]] = []
    for name in frames:
        p = out / name / "keypoints.csv"
        if not p.is_file():
            continue
        try:
            per.append(read_keypoints_csv(p))
        except InputError as exc:
            log.warning("%s/%s", name, one_line(exc))
            continue
        labels.append(name)
    if not per:
        return None
    axes = [a for a in AXES if all(a in t["axes"] for t in per)]
    names = list(dict.fromkeys(k for t in per for k in t["tracks"]))
    nan = np.full(len(axes), np.nan)
    tracks = {k: np.array([t["tracks"][k][0, [t["axes"].index(a) for a in axes]] if k in t["tracks"] else nan
                           for t in per]) for k in names}
    return {"frames": labels, "axes": axes, "units": per[0]["units"], "tracks": tracks, "file": "keypoints.csv"}


def tracks_table(tracks: Dict[str, Any], axis: str = "x", keypoints: Optional[Sequence[str]] = None):
    """A long pandas table (``frame`` position, ``keypoint``, ``value`` of ``axis``) for a line plot;
    empty when ``axis`` is not among the tracks' coordinates."""
    import pandas as pd

    rows = []
    if axis in tracks["axes"]:
        k = tracks["axes"].index(axis)
        for name, arr in tracks["tracks"].items():
            if keypoints and name not in keypoints:
                continue
            rows += [{"frame": i, "keypoint": name, "value": float(v)} for i, v in enumerate(arr[:, k])
                     if np.isfinite(v)]
    return pd.DataFrame(rows, columns=["frame", "keypoint", "value"])


__all__ = ["Staged", "stage_upload", "safe_name", "default_settings", "parse_box", "build_config", "settings_key",
           "calibration_views", "Preview", "preview_mask", "overlay", "NetworkCache", "reconstruct", "Stopped",
           "read_frames_json", "FrameFiles", "frame_files", "run_files", "zip_outputs", "embedding_glb",
           "read_keypoints_csv", "keypoint_tracks", "tracks_table", "AXES", "released_weights", "MASK_AUTO", "MASK_BOX",
           "MASK_FILE"]
