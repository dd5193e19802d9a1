"""The real-data protocol on a :class:`~.capture_set.CaptureEvalSet` (paper Table A1): each camera of
each frame in turn is the input, the frame's other cameras are the targets; every method's
reconstruction is rendered into the targets' mouse-centred crop cameras and scored by PSNR / SSIM /
LPIPS against the background-removed crops and by IoU against the crops' masks.

Results have the structure of :func:`moremouse.evaluation.runner.evaluate_methods` (``per_view``
with ``views`` = (item, target) pairs, ``controls`` for the methods that read their image), so
:func:`~moremouse.evaluation.runner.write_evaluation` writes the same tables, per-view CSV and
paired comparisons (intervals over the items, i.e. over input views and frames). Controls: *blank*
(white image, the real mask and camera) and *shuffled* (:meth:`CaptureEvalSet.shuffled_partner`'s
image, with the item's own input pose).
"""

from __future__ import annotations

import logging
import time
from pathlib import Path
from typing import Any, Dict, List, Mapping, Optional

import torch
from tqdm import tqdm

from ..cameras import Cameras
from ..metrics import MetricSuite
from ..perceptual import lpips_or_reason
from ..utils.images import save_png, tile_grid
from .capture_set import CaptureEvalSet, CaptureItem
from .controls import CONTROLS, ControlInput, uses_image

log = logging.getLogger(__name__)


def _inputs(ds: CaptureEvalSet, i: int, controls: bool) -> Dict[Optional[str], ControlInput]:
    it = ds[i]
    out: Dict[Optional[str], ControlInput] = {None: ControlInput(it.input_rgb, it.input_mask, it.input_camera, i)}
    if controls:
        blank = ds.bg.to(it.input_rgb).expand_as(it.input_rgb).clone()
        out["blank"] = ControlInput(blank, it.input_mask.clone(), it.input_camera, i)
        j = ds.shuffled_partner(i)
        other = ds[j]
        cam = Cameras(other.input_camera.K, it.input_camera.R, it.input_camera.t, it.input_camera.width,
                      it.input_camera.height, None, list(it.input_camera.names))
        out["shuffled"] = ControlInput(other.input_rgb, other.input_mask, cam, j)
    return out


def evaluate_capture(methods: Mapping[str, Any], ds: CaptureEvalSet, lpips_trunk: Optional[str] = None,
                     allow_random_lpips_trunk: bool = False, controls: bool = True,
                     control_methods: Optional[List[str]] = None, out_dir: Optional[Path] = None,
                     preview_items: int = 6, progress: bool = True) -> Dict[str, Dict[str, Any]]:
    """Score every method on every item of ``ds`` (module docstring); writes ``qualitative.png``
    (per preview item: input | ground-truth targets, then one row per method) into ``out_dir``."""
    handle, lpips_status = lpips_or_reason(lpips_trunk, allow_random_lpips_trunk)
    controlled = [n for n, m in methods.items() if controls and uses_image(m)
                  and (control_methods is None or n in control_methods)]
    runs = [(n, None) for n in methods] + [(n, c) for n in controlled for c in CONTROLS]
    suites = {r: MetricSuite(handle, lpips_reason=lpips_status) for r in runs}
    seconds = {n: 0.0 for n in methods}
    views: List[tuple] = []
    grid: List[List[torch.Tensor]] = []
    for i in tqdm(range(len(ds)), desc="evaluate real", disable=not progress):
        it: CaptureItem = ds[i]
        views += [(i, j) for j in range(len(it.target_cameras))]
        inputs = _inputs(ds, i, bool(controlled))
        rows = {}
        for name, control in runs:
            inp = inputs[control]
            t0 = time.perf_counter()
            pred = methods[name].predict(inp.rgb, inp.mask, it.target_cameras, input_camera=inp.camera)
            suites[(name, control)].update(pred["rgb"].float(), it.target_rgb, pred["mask"].float(), it.target_mask)
            if control is None:
                seconds[name] += time.perf_counter() - t0
                rows[name] = list(pred["rgb"].float())
        if i < preview_items:
            grid += _preview_rows(it, rows)
    results: Dict[str, Dict[str, Any]] = {}
    for (name, control), suite in suites.items():
        s = suite.summary()
        s["per_view"] = {"views": views, **{k: list(v) for k, v in suite.values.items()}}
        if control is None:
            s["seconds_per_frame"] = seconds[name] / max(len(ds), 1)
            s["label"] = getattr(methods[name], "label", name)
            results[name] = s
        else:
            results[name].setdefault("controls", {})[control] = s
    if out_dir is not None and grid:
        save_png(Path(out_dir) / "qualitative.png", tile_grid(grid))
    return results


def _preview_rows(it: CaptureItem, preds: Mapping[str, List[torch.Tensor]]) -> List[List[torch.Tensor]]:
    """[input resized to the crop size, ground-truth targets...] then per method [blank, renders...]."""
    import torch.nn.functional as F

    R = it.target_rgb.shape[1]
    inp = F.interpolate(it.input_rgb.permute(2, 0, 1)[None], size=(R, R), mode="area")[0].permute(1, 2, 0)
    rows = [[inp, *list(it.target_rgb)]]
    for name, imgs in preds.items():
        rows.append([torch.ones_like(inp), *imgs])
    return rows


def describe(ds: CaptureEvalSet) -> Dict[str, Any]:
    """What the set is, for the notes of the results."""
    return {"capture": str(ds.root), "frames": sorted({it.frame_id for it in ds.items}), "items": len(ds),
            "cameras": list(ds.seq.cameras.names), "crop": f"{ds.cfg.resolution}² at fraction {ds.cfg.crop_fraction}",
            "masks": "segmenter " + str(ds.cfg.segmenter) if ds.segmenter is not None else
            str(ds.seq.meta.get("mask_source", "the capture's masks")),
            "placement": {str(k): v.get("mode") for k, v in ds.placements.items()},
            "input": f"fraction {ds.input_fraction}, size {list(ds.input_size)}"}


__all__ = ["evaluate_capture", "describe"]
