"""Outputs of the real-frame evaluation: ``real_frame.json``, ``real_frame.md``, ``real_frame.png``."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Dict, List, Mapping, Sequence

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor

from ..utils.images import save_png, tile_grid, to_uint8
from ..utils.paths import atomic_path

OUTLINE = (1.0, 0.1, 0.1)  # fit-mask outline
INPUT_CAM = (0.1, 0.3, 1.0)  # frame of the input camera's render


def outline(mask: Tensor) -> Tensor:
    """(H,W) bool boundary pixels of a (H,W[,1]) mask (pixels > 0.5 with a 4-neighbour outside)."""
    m = (mask[..., 0] if mask.dim() == 3 else mask) > 0.5
    p = F.pad(m[None, None].float(), (1, 1, 1, 1))[0, 0] > 0.5
    inner = p[:-2, 1:-1] & p[2:, 1:-1] & p[1:-1, :-2] & p[1:-1, 2:]
    return m & ~inner


def overlay(rgb: Tensor, mask: Tensor, framed: bool = False) -> Tensor:
    """(H,W,3) image with the mask's outline drawn on it (and a 2-px frame when ``framed``)."""
    out = rgb.float().clone()
    out[outline(mask)] = torch.tensor(OUTLINE)
    if framed:
        c = torch.tensor(INPUT_CAM)
        out[:2], out[-2:], out[:, :2], out[:, -2:] = c, c, c, c
    return out


def letterbox(img: Tensor, size: Sequence[int]) -> np.ndarray:
    """(h,w,3) image scaled to fit (H, W) and centred on white, uint8 (inputs are square, renders not)."""
    from PIL import Image

    H, W = size
    a = to_uint8(img)
    s = min(H / a.shape[0], W / a.shape[1])
    h, w = max(1, round(a.shape[0] * s)), max(1, round(a.shape[1] * s))
    canvas = np.full((H, W, 3), 255, np.uint8)
    y, x = (H - h) // 2, (W - w) // 2
    canvas[y:y + h, x:x + w] = np.asarray(Image.fromarray(a).resize((w, h), Image.BILINEAR))
    return canvas


def figure(vis: Mapping[str, Any]) -> np.ndarray:
    """Rows: the real tiles with the fit outline, then one row per input view: preprocessed input |
    renders in the 6 cameras with the fit outline (input camera framed blue) | blank-input render
    in the input camera."""
    h, w = vis["render_size"]
    fit = vis["fit"]
    tiles = F.interpolate(vis["tiles"].permute(0, 3, 1, 2), size=(h, w), mode="area").permute(0, 2, 3, 1)
    white = np.full((h, w, 3), 255, np.uint8)
    rows: List[List[Any]] = [[white, *[overlay(tiles[c], fit[c]) for c in range(len(fit))], white]]
    for k, (inp, renders, blank) in enumerate(zip(vis["inputs"], vis["renders"], vis["blank_renders"])):
        rows.append([letterbox(inp, (h, w)), *[overlay(renders[c], fit[c], framed=c == k) for c in range(len(fit))],
                     overlay(blank, fit[k], framed=True)])
    return tile_grid(rows, pad=3)


def _f(x: Any) -> str:
    return "—" if x is None else f"{x:.4f}"


def markdown(res: Mapping[str, Any]) -> str:
    """The results table (one row per input view + the mean), the cross-view IoU matrix and notes."""
    pre, place = res["preprocess"], res["placement"]["canonical"]
    src = pre["sources"]
    names = res["cameras"]
    lines = [f"# Real frame: markerless_mouse_1 frame 0, {len(names)} input views", "",
             f"- checkpoint: {res['checkpoint']}", f"- model frame: {res['model_frame']}; placement: {place['mode']}"
             + (f" (heading {place['heading_deg']:.1f}°, body pitch {place['body_pitch_deg']:.1f}°)"
                if "heading_deg" in place else ""),
             f"- input: fraction {pre['input_fraction']} ({src['input_fraction']}), {pre['input_size'][0]}x"
             f"{pre['input_size'][1]} ({src['input_size']}), background {pre['background']} ({src['background']}), "
             f"mask_input={pre['mask_input']} (pixels outside the fit mask set to the background)",
             f"- renders and masks at {res['render_size'][1]}x{res['render_size'][0]}; IoU = predicted opacity > 0.5 "
             "vs the MAMMAL fit's projected mask (fit-derived, not a segmentation)", "",
             "| input view | IoU input cam | mean IoU other 5 | blank: IoU input cam | blank: mean IoU other 5 "
             "| IoU vs blank | predicted area (input cam) |", "|---|---|---|---|---|---|---|"]
    for v in res["views"]:
        k = v["input_view"]
        lines.append(f"| {k} ({v['camera']}) | {_f(v['iou_input_cam'])} | {_f(v['iou_other_cams']['mean'])} | "
                     f"{_f(v['blank']['iou_input_cam'])} | {_f(v['blank']['iou_other_cams']['mean'])} | "
                     f"{_f(v['iou_vs_blank'])} | {_f(v['pred_mask_area'][k])} |")
    s = res["summary"]
    lines += [f"| mean | {_f(s['iou_input_cam'])} | {_f(s['iou_other_cams'])} | {_f(s['blank_iou_input_cam'])} | "
              f"{_f(s['blank_iou_other_cams'])} | {_f(s['iou_vs_blank'])} | |", "",
              "IoU between the reconstructions from two input views, mean over the same "
              f"{len(names)} cameras (off-diagonal mean {_f(s['cross_view_iou_mean'])}):", "",
              "| from \\ vs | " + " | ".join(str(j) for j in range(len(names))) + " |",
              "|---" * (len(names) + 1) + "|"]
    for i, row in enumerate(res["cross_view_iou"]):
        lines.append(f"| {i} | " + " | ".join(_f(x) for x in row) + " |")
    lines += ["", f"Fit mask area per camera (fraction of the image): {', '.join(_f(a) for a in res['fit_mask_area'])}",
              "Blank: an all-background image with the real input's mask and camera; a model whose scores do not "
              "drop with it is not reading the image."]
    if res.get("estimated_placement"):
        from .real_frame_pose import markdown as pose_markdown

        lines += ["", "## Placed by the pose estimate (no fit used), each view the input in turn", "",
                  pose_markdown(res["estimated_placement"])]
    return "\n".join(lines) + "\n"


def write_real_frame(res: Dict[str, Any], out: Path) -> Dict[str, Path]:
    """Write the three files atomically; ``res`` holds ``visuals`` (only the figure uses them)."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    paths = {"json": out / "real_frame.json", "md": out / "real_frame.md", "png": out / "real_frame.png"}
    with atomic_path(paths["json"]) as tmp:
        tmp.write_text(json.dumps({k: v for k, v in res.items() if k != "visuals"}, indent=1))
    with atomic_path(paths["md"]) as tmp:
        tmp.write_text(markdown(res))
    save_png(paths["png"], figure(res["visuals"]))
    return paths
