"""Scoring the avatar on held-out views: PSNR / SSIM on the ground-truth mask's bounding box, LPIPS
(real trunk only, else its reason), mask IoU on the whole image; pictures rendered | ground truth.

Views fall into three groups: ``novel_view`` (training frames, held-out cameras), ``novel_pose``
(held-out frames, training cameras) and ``novel_both`` (held-out frames, held-out cameras).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Dict, List, Optional, Tuple

import torch
from torch import Tensor

from ..metrics.image import mask_iou, psnr, ssim
from ..utils.images import save_png, tile_grid
from ..utils.paths import atomic_path

GROUPS = ("novel_view", "novel_pose", "novel_both")
MIN_BOX = 11  # SSIM's Gaussian window


def mask_bbox(mask: Tensor, min_size: int = MIN_BOX) -> Tuple[int, int, int, int]:
    """(H,W[,1]) mask -> (r0, r1, c0, c1) bounding box of mask > 0.5, grown to at least ``min_size`` px
    a side (the whole image when the mask is empty)."""
    m = mask.reshape(mask.shape[0], mask.shape[1]) > 0.5
    H, W = m.shape
    if not bool(m.any()):
        return 0, H, 0, W
    rows, cols = torch.nonzero(m.any(1)).squeeze(1), torch.nonzero(m.any(0)).squeeze(1)
    box = [int(rows[0]), int(rows[-1]) + 1, int(cols[0]), int(cols[-1]) + 1]
    for lo, hi, size in ((0, 1, H), (2, 3, W)):
        need = min(min_size, size) - (box[hi] - box[lo])
        if need > 0:
            box[lo] = max(0, box[lo] - (need + 1) // 2)
            box[hi] = min(size, box[lo] + min(min_size, size))
            box[lo] = box[hi] - min(min_size, size)
    return tuple(box)


def score_views(pred_rgb: Tensor, pred_mask: Tensor, gt_rgb: Tensor, gt_mask: Tensor,
                lpips=None) -> Dict[str, List[Optional[float]]]:
    """Per-view metrics of V views: pred_rgb / gt_rgb (V,H,W,3), pred_mask / gt_mask (V,H,W,1).

    Returns {psnr, ssim, lpips, iou: [V floats]} (lpips None without a handle)."""
    out: Dict[str, List[Optional[float]]] = {"psnr": [], "ssim": [], "lpips": [], "iou": []}
    for v in range(pred_rgb.shape[0]):
        r0, r1, c0, c1 = mask_bbox(gt_mask[v])
        p = pred_rgb[v:v + 1, r0:r1, c0:c1].clamp(0, 1)
        t = gt_rgb[v:v + 1, r0:r1, c0:c1]
        out["psnr"].append(float(psnr(p, t)[0]))
        out["ssim"].append(float(ssim(p, t)[0]))
        out["lpips"].append(float(lpips.distance(p, t)[0]) if lpips is not None and min(p.shape[1:3]) >= 32 else None)
        out["iou"].append(float(mask_iou(pred_mask[v:v + 1], gt_mask[v:v + 1])[0]))
    return out


def view_group(holdout_frame: bool, holdout_camera: bool) -> Optional[str]:
    if holdout_frame and holdout_camera:
        return "novel_both"
    if holdout_frame:
        return "novel_pose"
    if holdout_camera:
        return "novel_view"
    return None  # a training view


def summarise(rows: List[Dict[str, Any]]) -> Dict[str, Dict[str, Any]]:
    """Mean of each metric per group over the rows {group, psnr, ssim, lpips, iou} (+ counts)."""
    out: Dict[str, Dict[str, Any]] = {}
    for g in GROUPS:
        sel = [r for r in rows if r["group"] == g]
        if not sel:
            continue
        entry: Dict[str, Any] = {"views": len(sel)}
        for k in ("psnr", "ssim", "lpips", "iou"):
            vals = [r[k] for r in sel if r[k] is not None]
            entry[k] = round(sum(vals) / len(vals), 4) if vals else None
        out[g] = entry
    return out


@torch.no_grad()
def score_frame(avatar, pose, cameras, images: Tensor, masks: Tensor, cam_ids: List[int], holdout_frame: bool,
                holdout_cams: List[int], frame_id: int, lpips=None, chunk: int = 6):
    """Render one frame in the cameras ``cam_ids`` (indices into ``cameras``/``images``) that belong to a
    group and score them. Returns (rows, pictures [(rendered, ground truth) (H,W,3)])."""
    wanted = [c for c in cam_ids if view_group(holdout_frame, c in holdout_cams) is not None]
    rows, pics = [], []
    if not wanted:
        return rows, pics
    gauss = avatar(pose)
    for s in range(0, len(wanted), chunk):
        ids = wanted[s:s + chunk]
        pred = avatar.splat(gauss, 0, cameras[ids])
        sc = score_views(pred["rgb"], pred["mask"], images[ids], masks[ids], lpips)
        for j, c in enumerate(ids):
            rows.append({"frame": int(frame_id), "camera": cameras.names[c],
                         "group": view_group(holdout_frame, c in holdout_cams), **{k: sc[k][j] for k in sc}})
            pics.append((pred["rgb"][j].clamp(0, 1).cpu(), images[c].cpu()))
    return rows, pics


def picture_grid(pics: List[Tuple[Tensor, Tensor]], max_rows: int = 8, per_row: int = 3):
    """rendered | ground truth pairs, ``per_row`` pairs a row."""
    pics = pics[:max_rows * per_row]
    rows = [sum(([p, g] for p, g in pics[i:i + per_row]), []) for i in range(0, len(pics), per_row)]
    return tile_grid(rows)


def write_summary(out_dir: Path, summary: Dict[str, Any], rows: List[Dict[str, Any]],
                  pics: List[Tuple[Tensor, Tensor]]) -> Dict[str, str]:
    """eval/summary.json, summary.md, per_view.csv and views.png (atomic writes)."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    with atomic_path(out_dir / "summary.json") as tmp:
        tmp.write_text(json.dumps({**summary, "per_view": rows}, indent=2))
    lines = [f"# AGAM held-out evaluation ({summary.get('experiment', 'run')}, step {summary.get('global_step')})", "",
             f"LPIPS: {summary.get('lpips_status')}; PSNR / SSIM on the ground-truth mask's bounding box, "
             "IoU of rendered opacity > 0.5 against the mask.", "",
             "| views | count | PSNR | SSIM | LPIPS | IoU |", "|---|---|---|---|---|---|"]
    for g, e in summary["groups"].items():
        lines.append(f"| {g} | {e['views']} | {e['psnr']} | {e['ssim']} | {e['lpips']} | {e['iou']} |")
    with atomic_path(out_dir / "summary.md") as tmp:
        tmp.write_text("\n".join(lines) + "\n")
    keys = ["frame", "camera", "group", "psnr", "ssim", "lpips", "iou"]
    with atomic_path(out_dir / "per_view.csv") as tmp:
        tmp.write_text("\n".join([",".join(keys)] + [",".join(str(r[k]) for k in keys) for r in rows]) + "\n")
    paths = {"summary": str(out_dir / "summary.json"), "summary_md": str(out_dir / "summary.md")}
    if pics:
        save_png(out_dir / "views.png", picture_grid(pics))
        paths["views"] = str(out_dir / "views.png")
    return paths


__all__ = ["GROUPS", "mask_bbox", "picture_grid", "score_frame", "score_views", "summarise", "view_group",
           "write_summary"]
