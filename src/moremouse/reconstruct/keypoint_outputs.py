"""Files and pictures made from the 22 MOUSE22 keypoints of a frame, and of a whole run.

**The per-frame record** (``kp``, what the estimator hands over; every array may be a numpy array or
nested lists; NaN marks a coordinate that was not estimated)::

    {"names":        22 str, exactly moremouse.body.keypoints.MOUSE22_NAMES in that order,
     "scene":        (22, 3) float, the dense-view scene frame: z up, the animal at the origin,
                     1 unit = 180 mm (the frame of the meshes),
     "camera_frame": (22, 3) float, the input camera's frame (x right, y down, z forward), scene units,
     "world_mm":     (22, 3) float or None, the rig's world frame in mm (given when camera.calibration is),
     "image_px":     (22, 2) float, (u, v) in pixels of the source photo, as ``Cameras.project`` gives
                     them: the centre of pixel (row i, column j) is (j + 0.5, i + 0.5),
     "visible":      (22,) bool or None (unknown)}

``world_mm`` and ``visible`` may also be absent (= None). Anything else (another
name order, a wrong shape, infinite values) is an :class:`~moremouse.errors.InputError` in one line.

**In frame.json** (:func:`keypoints_json`, read back exactly by :func:`keypoints_from_json`)::

    "keypoints": {"format": "moremouse-keypoints/1", "names": [...],
                  "units": "mm" | "scene units (1 = 180 mm)",   # units of the x, y, z columns
                  "xyz": "world_mm" | "scene",                  # the array those columns hold
                  "scene": [[x, y, z], ...], "camera_frame": [...], "world_mm": [...] | null,
                  "image_px": [[u, v], ...], "visible": [true, ...] | null,
                  "conventions": {"scene": "...", ...}}         # each array's frame and units, in words

Non-finite numbers are written as null (and read back as NaN), so the file is standard JSON.

**Per frame** (:func:`write_frame_keypoints`): ``keypoints.csv`` (columns ``name, x, y, z, u, v,
visible, units``; x, y, z in mm when the frame has ``world_mm``, else in scene units) and
``keypoints.png`` (the source photo with the keypoints and the MOUSE22 bones; left side blue, right
side orange, midline green; a keypoint marked not visible is drawn as a ring).

**Per run** (:func:`write_run_keypoints`), for frames ``(frame id, kp or None)`` in run order:

* ``keypoints.csv``: ``frame, index, name, x, y, z, u, v, visible, units``, 22 rows per frame,
  NaN (empty ``visible``) for a frame without keypoints; x, y, z in mm when every frame with
  keypoints has ``world_mm``, else in scene units;
* ``keypoints_dannce.mat`` (MATLAB v5, ``scipy.io.savemat``): ``pred`` (N, 3, 22) as DANNCE's
  predictions (NaN for frames without keypoints), ``sampleID`` (N,) the frame indices,
  ``frame_names`` (N,) and ``joint_names`` (22,) cell arrays, ``joints_idx`` (21, 2) the bones
  (1-based, as Label3D skeletons), ``visible`` (N, 22) (1 / 0, NaN unknown), ``units``,
  ``coordinates``; with smoothing also ``pred_smoothed`` and ``smoothing`` (the filter's parameters);
* ``keypoints.slp`` (SLEAP, through ``sleap-io``; skipped with one logged line when the library is
  missing or no source is given): a skeleton ``mouse22`` (the nodes, the bones, the left / right
  symmetries), one video (the input video, or the list of the run's image files) and one predicted
  instance per frame with keypoints, points = ``image_px`` - 0.5 (SLEAP puts pixel centres on
  integers), not-visible keypoints flagged so, point scores 1 (no confidence is estimated);
* ``keypoints_smoothed.csv`` (columns of ``keypoints.csv``): x, y, z and u, v smoothed over time by
  :class:`~moremouse.reconstruct.smoothing.SavitzkyGolay` (default window 7 frames, degree 2,
  zero phase, NaN-tolerant), when ``smooth`` (default: more than one frame);
* ``keypoints_info.json``: units, coordinate frame, names, bones, frame count, the source, the
  smoothing filter with its parameters (or null), the files.

Every file is written atomically (temp file + rename).
"""

from __future__ import annotations

import csv
import logging
import math
import os
from pathlib import Path
from typing import Any, Dict, List, Mapping, Optional, Sequence, Tuple, Union

import numpy as np

from ..body.keypoints import MOUSE22_BONES, MOUSE22_NAMES
from ..errors import InputError
from ..utils.images import save_png
from ..utils.paths import atomic_path
from .runs import write_json
from .smoothing import SavitzkyGolay

log = logging.getLogger("moremouse.reconstruct")

KEYPOINTS_FORMAT = "moremouse-keypoints/1"
SCENE_UNITS = "scene units (1 = 180 mm)"
MM = "mm"
N_KP = len(MOUSE22_NAMES)
#: frame, units and meaning of each array of the record
CONVENTIONS = {
    "scene": f"dense-view scene frame (z up, animal at the origin), {SCENE_UNITS}",
    "camera_frame": f"input camera frame (x right, y down, z forward), {SCENE_UNITS}",
    "world_mm": "rig world frame of the calibration, mm",
    "image_px": "source photo pixels (u right, v down); the centre of pixel (row i, column j) is (j + 0.5, i + 0.5)",
    "visible": "true when the keypoint is visible in the photo; null when unknown",
}
#: the arrays of a record: (key, columns, required)
ARRAYS = (("scene", 3, True), ("camera_frame", 3, True), ("world_mm", 3, False), ("image_px", 2, True))
#: SLEAP puts pixel centres on integer coordinates, ``Cameras.project`` at + 0.5
SLEAP_OFFSET = -0.5
#: the smoother of the per-run files
DEFAULT_SMOOTHER = SavitzkyGolay()
RUN_COLUMNS = ("frame", "index", "name", "x", "y", "z", "u", "v", "visible", "units")
FRAME_COLUMNS = ("name", "x", "y", "z", "u", "v", "visible", "units")

#: Okabe-Ito colours: left side, right side, midline
LEFT, RIGHT, MID = (0, 114, 178), (230, 159, 0), (0, 158, 115)


# -- the record ------------------------------------------------------------------------------------
def _array(kp: Mapping[str, Any], key: str, cols: int, required: bool, what: str) -> Optional[np.ndarray]:
    v = kp.get(key)
    if v is None:
        if required:
            raise InputError(f"{what}: {key!r} is missing (a ({N_KP}, {cols}) array)")
        return None
    try:
        a = np.array(v, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError(f"{what}: {key!r} must be a ({N_KP}, {cols}) array of numbers, "
                         f"got {type(v).__name__}") from None
    if a.shape != (N_KP, cols):
        raise InputError(f"{what}: {key!r} must be a ({N_KP}, {cols}) array, got shape {tuple(a.shape)}")
    if np.isinf(a).any():
        raise InputError(f"{what}: {key!r} holds infinite values (use NaN for a keypoint that was not estimated)")
    return a


def _visible(v: Any, what: str) -> Optional[np.ndarray]:
    if v is None:
        return None
    try:
        a = np.array(v)
    except (TypeError, ValueError):
        a = np.array(None)
    if a.shape != (N_KP,) or not (a.dtype == bool or (np.issubdtype(a.dtype, np.number)
                                                      and np.isin(a, (0, 1)).all())):
        raise InputError(f"{what}: 'visible' must be ({N_KP},) booleans or None, got "
                         f"{'shape ' + str(tuple(a.shape)) if a.shape != (N_KP,) else 'values ' + str(a.dtype)}")
    return a.astype(bool)


def as_keypoints(kp: Any, what: str = "keypoints") -> Dict[str, Any]:
    """The checked record (module doc) with float64 arrays; ``kp`` may also be its JSON form."""
    if not isinstance(kp, Mapping):
        raise InputError(f"{what}: expected a dict with names, scene, camera_frame, image_px, got {type(kp).__name__}")
    if kp.get("format") is not None:
        return keypoints_from_json(kp, what)
    names = kp.get("names")
    if not isinstance(names, (list, tuple)) or tuple(names) != MOUSE22_NAMES:
        got = names if not isinstance(names, (list, tuple)) else f"{len(names)} names starting {list(names[:3])}"
        raise InputError(f"{what}: 'names' must be the {N_KP} MOUSE22 names in order "
                         f"(moremouse.body.keypoints.MOUSE22_NAMES), got {got}")
    rec: Dict[str, Any] = {"names": list(MOUSE22_NAMES)}
    for key, cols, required in ARRAYS:
        rec[key] = _array(kp, key, cols, required, what)
    rec["visible"] = _visible(kp.get("visible"), what)
    return rec


def best_xyz(kp: Mapping[str, Any]) -> Tuple[str, np.ndarray, str]:
    """(key, (22,3) array, units) of the best coordinates of a checked record: world_mm, else scene."""
    if kp.get("world_mm") is not None:
        return "world_mm", kp["world_mm"], MM
    return "scene", kp["scene"], SCENE_UNITS


def _json_numbers(a: np.ndarray) -> List[List[Optional[float]]]:
    return [[float(x) if math.isfinite(x) else None for x in row] for row in a.tolist()]


def keypoints_json(kp: Any) -> Dict[str, Any]:
    """The JSON entry ``"keypoints"`` of frame.json for a record (or its JSON form: checked, rewritten)."""
    rec = as_keypoints(kp)
    key, _, units = best_xyz(rec)
    out: Dict[str, Any] = {"format": KEYPOINTS_FORMAT, "names": rec["names"], "units": units, "xyz": key}
    for k, _, _ in ARRAYS:
        out[k] = None if rec[k] is None else _json_numbers(rec[k])
    out["visible"] = None if rec["visible"] is None else [bool(v) for v in rec["visible"]]
    out["conventions"] = dict(CONVENTIONS)
    return out


def keypoints_from_json(d: Any, what: str = "keypoints") -> Dict[str, Any]:
    """The record of a frame.json ``"keypoints"`` entry (null numbers -> NaN)."""
    if not isinstance(d, Mapping):
        raise InputError(f"{what}: expected a JSON object, got {type(d).__name__}")
    if d.get("format") != KEYPOINTS_FORMAT:
        raise InputError(f"{what}: format {d.get('format')!r} is not {KEYPOINTS_FORMAT!r}")
    rec: Dict[str, Any] = {"names": d.get("names"), "visible": d.get("visible")}
    for key, _, _ in ARRAYS:
        v = d.get(key)
        if isinstance(v, list):
            v = [[np.nan if x is None else x for x in row] if isinstance(row, list) else row for row in v]
        rec[key] = v
    return as_keypoints(rec, what)


# -- one frame -------------------------------------------------------------------------------------
def _side(name: str) -> Tuple[int, int, int]:
    return LEFT if name.startswith("left_") else RIGHT if name.startswith("right_") else MID


def draw_keypoints(rgb: np.ndarray, image_px: Any, visible: Any = None) -> np.ndarray:
    """(H,W,3) uint8: ``rgb`` with the 22 keypoints (u, v as in the record) and the MOUSE22 bones."""
    from PIL import Image, ImageDraw

    rgb = _check_rgb(rgb)
    uv = _array({"image_px": image_px}, "image_px", 2, True, "draw_keypoints")
    vis = _visible(visible, "draw_keypoints")
    h, w = rgb.shape[:2]
    lw, r = max(1, round(max(h, w) / 300)), max(3, round(max(h, w) / 120))
    im = Image.fromarray(rgb)
    draw = ImageDraw.Draw(im)
    p = uv - 0.5  # PIL: integer coordinates at pixel centres
    ok = np.isfinite(p).all(1)
    for a, b in MOUSE22_BONES:
        if ok[a] and ok[b]:
            ca, cb = _side(MOUSE22_NAMES[a]), _side(MOUSE22_NAMES[b])
            draw.line([tuple(p[a]), tuple(p[b])], fill=ca if ca == cb else MID, width=lw)
    for i, name in enumerate(MOUSE22_NAMES):
        if not ok[i]:
            continue
        x, y = p[i]
        box = [x - r, y - r, x + r, y + r]
        if vis is None or vis[i]:
            draw.ellipse(box, fill=_side(name), outline=(255, 255, 255), width=max(1, lw // 2))
        else:
            draw.ellipse(box, outline=_side(name), width=lw)
    return np.asarray(im)


def _check_rgb(rgb: Any) -> np.ndarray:
    a = np.asarray(rgb)
    if a.ndim != 3 or a.shape[2] != 3 or a.dtype != np.uint8 or 0 in a.shape:
        raise InputError(f"source photo must be an (H, W, 3) uint8 array, got shape {tuple(a.shape)} dtype {a.dtype}")
    return np.ascontiguousarray(a)


def _num(x: float) -> str:
    return repr(float(x)) if math.isfinite(x) else "nan"


def _vis(v: Optional[np.ndarray], i: int) -> str:
    return "" if v is None else str(int(bool(v[i])))


def _write_csv(path: Path, header: Sequence[str], rows: Sequence[Sequence[Any]]) -> None:
    with atomic_path(path, suffix=".csv") as tmp:
        with open(tmp, "w", newline="", encoding="utf-8") as fh:
            w = csv.writer(fh)
            w.writerow(header)
            w.writerows(rows)


def write_frame_keypoints(folder: os.PathLike, kp: Any, source_rgb: Any) -> Dict[str, Path]:
    """``keypoints.csv`` and ``keypoints.png`` of one frame into ``folder`` (module doc); returns
    ``{"keypoints_csv": path, "keypoints_png": path}``."""
    rec = as_keypoints(kp)
    rgb = _check_rgb(source_rgb)
    folder = Path(folder)
    _, xyz, units = best_xyz(rec)
    uv, vis = rec["image_px"], rec["visible"]
    rows = [[n, *(_num(c) for c in xyz[i]), *(_num(c) for c in uv[i]), _vis(vis, i), units]
            for i, n in enumerate(rec["names"])]
    files = {"keypoints_csv": folder / "keypoints.csv", "keypoints_png": folder / "keypoints.png"}
    _write_csv(files["keypoints_csv"], FRAME_COLUMNS, rows)
    save_png(files["keypoints_png"], draw_keypoints(rgb, uv, vis))
    return files


# -- a run -----------------------------------------------------------------------------------------
Source = Union[None, str, os.PathLike, Sequence[Union[str, os.PathLike]]]


def _frames(frames: Any) -> Tuple[List[str], List[Optional[Dict[str, Any]]]]:
    ids: List[str] = []
    recs: List[Optional[Dict[str, Any]]] = []
    try:
        items = list(frames)
    except TypeError:
        raise InputError(f"frames must be a list of (frame id, keypoints or None), "
                         f"got {type(frames).__name__}") from None
    for item in items:
        if not isinstance(item, (tuple, list)) or len(item) != 2 or not isinstance(item[0], str) or not item[0]:
            raise InputError(f"frames must be (frame id, keypoints or None) pairs with a non-empty str id, "
                             f"got {str(item)[:80]!r}")
        ids.append(item[0])
        recs.append(None if item[1] is None else as_keypoints(item[1], f"keypoints of frame {item[0]}"))
    if not ids:
        raise InputError("frames is empty: no frame to write keypoints for")
    dup = sorted({i for i in ids if ids.count(i) > 1})
    if dup:
        raise InputError(f"frame ids must be unique, repeated: {', '.join(dup[:5])}")
    return ids, recs


def _indices(indices: Optional[Sequence[Any]], n: int, ordered: bool) -> np.ndarray:
    if indices is None:
        return np.arange(n)
    try:
        idx = np.array(list(indices))
    except TypeError:
        raise InputError("indices must be a list of frame indices, one per frame") from None
    if idx.shape != (n,) or not np.issubdtype(idx.dtype, np.integer) or (idx < 0).any():
        raise InputError(f"indices must be {n} non-negative integers (one per frame), "
                         f"got {idx.shape[0] if idx.ndim else 0} values of type {idx.dtype}")
    if ordered and (np.diff(idx) <= 0).any():
        i = int(np.nonzero(np.diff(idx) <= 0)[0][0])
        raise InputError(f"smoothing needs the frames in time order: index {int(idx[i + 1])} follows {int(idx[i])}")
    return idx


def _stack(recs: List[Optional[Dict[str, Any]]], use_mm: bool):
    """(xyz (N,22,3), uv (N,22,2), visible (N,22) float: 1 / 0 / NaN) of the frames."""
    n = len(recs)
    xyz, uv, vis = np.full((n, N_KP, 3), np.nan), np.full((n, N_KP, 2), np.nan), np.full((n, N_KP), np.nan)
    for i, r in enumerate(recs):
        if r is None:
            continue
        xyz[i] = r["world_mm"] if use_mm else r["scene"]
        uv[i] = r["image_px"]
        if r["visible"] is not None:
            vis[i] = r["visible"]
    return xyz, uv, vis


def _run_rows(ids: Sequence[str], idx: np.ndarray, xyz: np.ndarray, uv: np.ndarray, vis: np.ndarray,
              units: str) -> List[List[Any]]:
    rows = []
    for f, (fid, k) in enumerate(zip(ids, idx)):
        for i, name in enumerate(MOUSE22_NAMES):
            v = "" if not math.isfinite(vis[f, i]) else str(int(vis[f, i]))
            rows.append([fid, int(k), name, *(_num(c) for c in xyz[f, i]), *(_num(c) for c in uv[f, i]), v, units])
    return rows


def _write_mat(path: Path, ids: Sequence[str], idx: np.ndarray, xyz: np.ndarray, vis: np.ndarray, units: str,
               coordinates: str, smoothed: Optional[np.ndarray], smoothing: Optional[Dict[str, Any]]) -> None:
    from scipy.io import savemat

    data: Dict[str, Any] = {
        "pred": np.ascontiguousarray(xyz.transpose(0, 2, 1)),  # (N, 3, 22)
        "sampleID": idx.astype(np.float64),
        "frame_names": np.array(list(ids), dtype=object),
        "joint_names": np.array(list(MOUSE22_NAMES), dtype=object),
        "joints_idx": np.array(MOUSE22_BONES, dtype=np.float64) + 1,
        "visible": vis, "units": units, "coordinates": coordinates,
    }
    if smoothed is not None:
        data["pred_smoothed"] = np.ascontiguousarray(smoothed.transpose(0, 2, 1))
        data["smoothing"] = {k: (v if isinstance(v, str) else float(v)) for k, v in smoothing.items()}
    with atomic_path(path, suffix=".mat") as tmp:
        savemat(tmp, data, do_compression=True, oned_as="column")


def _slp_video(sio: Any, source: Source):
    if isinstance(source, (str, os.PathLike)):
        fn = str(Path(source).resolve())
        meta = {"type": "MediaVideo", "filename": fn}
        return sio.Video(filename=fn, backend_metadata=meta, open_backend=False), False
    files = [str(Path(p).resolve()) for p in source]
    return sio.Video(filename=files, backend_metadata={"type": "ImageVideo", "filename": files[0], "filenames": files},
                     open_backend=False), True


def _write_slp(path: Path, source: Source, idx: np.ndarray, uv: np.ndarray, vis: np.ndarray,
               have: Sequence[bool]) -> bool:
    """keypoints.slp; False (with one logged line) when sleap-io is missing or there is no source."""
    try:
        import sleap_io as sio
    except ImportError:
        log.warning("keypoints.slp skipped: sleap-io is not installed (pip install 'moremouse[keypoints]')")
        return False
    if source is None:
        log.warning("keypoints.slp skipped: no input video or image files were given for its video")
        return False
    skeleton = sio.Skeleton(nodes=list(MOUSE22_NAMES), name="mouse22",
                            edges=[(MOUSE22_NAMES[a], MOUSE22_NAMES[b]) for a, b in MOUSE22_BONES])
    for name in MOUSE22_NAMES:
        if name.startswith("left_") and "right_" + name[5:] in MOUSE22_NAMES:
            skeleton.add_symmetry(name, "right_" + name[5:])
    video, images = _slp_video(sio, source)
    frames = []
    for f in range(len(uv)):
        if not have[f]:
            continue
        inst = sio.PredictedInstance.from_numpy(uv[f] + SLEAP_OFFSET, skeleton=skeleton,
                                                point_scores=np.ones(N_KP), score=1.0)
        inst.points["visible"] &= ~(vis[f] == 0)  # flagged not visible; the position is kept
        frames.append(sio.LabeledFrame(video=video, frame_idx=int(f if images else idx[f]), instances=[inst]))
    labels = sio.Labels(labeled_frames=frames, videos=[video], skeletons=[skeleton])
    with atomic_path(path, suffix=".slp") as tmp:
        sio.save_slp(labels, str(tmp), verbose=False)
    return True


def write_run_keypoints(out_dir: os.PathLike, frames: Sequence[Tuple[str, Any]], *, source: Source = None,
                        indices: Optional[Sequence[int]] = None, smooth: Optional[bool] = None,
                        smoother: SavitzkyGolay = DEFAULT_SMOOTHER) -> Dict[str, Path]:
    """The per-run keypoint files (module doc) of ``frames`` = [(frame id, kp or None), ...] in run
    (time) order, into ``out_dir``; returns {key: path} ({} and nothing written when no frame has
    keypoints).

    ``source``: the input video's path, or the image file of each frame (a list as long as
    ``frames``), for ``keypoints.slp``; ``indices``: each frame's index in the video (default its
    position); ``smooth``: write the smoothed trajectory (default: more than one frame; the frames
    must then be in time order)."""
    ids, recs = _frames(frames)
    smooth = len(ids) > 1 if smooth is None else bool(smooth)
    idx = _indices(indices, len(ids), ordered=smooth)
    if source is not None and not isinstance(source, (str, os.PathLike)):
        source = list(source)
        if len(source) != len(ids) or not all(isinstance(p, (str, os.PathLike)) for p in source):
            raise InputError(f"source must be a video path or one image path per frame ({len(ids)}), "
                             f"got {len(source)} entries")
    have = [r is not None for r in recs]
    if not any(have):
        log.info("no frame has keypoints: no per-run keypoint files written")
        return {}
    use_mm = all(r["world_mm"] is not None for r in recs if r is not None)
    if not use_mm and any(r["world_mm"] is not None for r in recs if r is not None):
        log.warning("some frames have no world_mm keypoints: the per-run files use scene units for every frame")
    units, coordinates = (MM, "world_mm") if use_mm else (SCENE_UNITS, "scene")
    xyz, uv, vis = _stack(recs, use_mm)
    out = Path(out_dir)
    files = {"keypoints_csv": out / "keypoints.csv", "keypoints_dannce_mat": out / "keypoints_dannce.mat"}
    _write_csv(files["keypoints_csv"], RUN_COLUMNS, _run_rows(ids, idx, xyz, uv, vis, units))
    s_xyz = smoother(xyz) if smooth else None
    info = smoother.describe() if smooth else None
    if smooth:
        files["keypoints_smoothed_csv"] = out / "keypoints_smoothed.csv"
        _write_csv(files["keypoints_smoothed_csv"], RUN_COLUMNS, _run_rows(ids, idx, s_xyz, smoother(uv), vis, units))
    _write_mat(files["keypoints_dannce_mat"], ids, idx, xyz, vis, units, coordinates, s_xyz, info)
    if _write_slp(out / "keypoints.slp", source, idx, uv, vis, have):
        files["keypoints_slp"] = out / "keypoints.slp"
    files["keypoints_info_json"] = out / "keypoints_info.json"
    meta = {"format": KEYPOINTS_FORMAT, "units": units, "xyz": coordinates, "conventions": dict(CONVENTIONS),
            "names": list(MOUSE22_NAMES), "bones": [list(b) for b in MOUSE22_BONES], "frames": len(ids),
            "frames_with_keypoints": int(sum(have)),
            "source": None if source is None else str(source) if isinstance(source, (str, os.PathLike))
            else [str(p) for p in source],
            "smoothing": info, "files": sorted(p.name for p in files.values())}
    write_json(files["keypoints_info_json"], meta)
    return files


__all__ = ["as_keypoints", "best_xyz", "draw_keypoints", "keypoints_from_json", "keypoints_json",
           "write_frame_keypoints", "write_run_keypoints", "KEYPOINTS_FORMAT", "SCENE_UNITS", "DEFAULT_SMOOTHER"]
