"""The avatar on the real frame 0 (issue #13 §3): the textured-mesh reference and the held-out scoring.

The reference is the MAMMAL fit mesh of the frame (``mouse_frame0.obj``, DANNCE world mm) with MAMMAL's
UVs and the real UV texture (``body/texture.py`` ``real``, rows flipped on loading), rendered unlit with
the project's mesh renderer in the held-out camera. Both the avatar and the reference are scored like
:mod:`moremouse.avatar.evaluate` (PSNR / SSIM on the ground-truth mask's bounding box, IoU of the
rendered opacity > 0.5) against the real image with its background removed (black).

Caveat (the data, not the code): the capture's masks are the same fit mesh projected through the
calibration, so the reference's IoU is about 1 by construction; its PSNR / SSIM are the real test.
"""

from __future__ import annotations

from pathlib import Path
from typing import Dict, List, Optional, Sequence

import torch
from torch import Tensor

from ..capture.loader import CaptureSequence
from .evaluate import score_views


def masked_ground_truth(seq: CaptureSequence, cam_ids: Sequence[int], frame: int = 0,
                        background: Sequence[float] = (0.0, 0.0, 0.0)):
    """(images (V,H,W,3) over ``background`` outside the mask, masks (V,H,W,1)) of ``cam_ids``."""
    fr = seq.frame(frame)
    imgs, masks = fr["images"][list(cam_ids)], fr["masks"][list(cam_ids)]
    bg = torch.tensor(list(background), dtype=imgs.dtype)
    return imgs * masks + bg * (1 - masks), masks


@torch.no_grad()
def render_textured_mesh(cameras, assets_root=None, texture: str = "real",
                         background: Sequence[float] = (0.0, 0.0, 0.0)) -> Dict[str, Tensor]:
    """The frame-0 MAMMAL fit mesh with ``texture`` (a :data:`MAMMAL_UV_TEXTURES` name or a path),
    rendered in ``cameras``. Returns rgb (V,H,W,3) over ``background`` and mask (V,H,W,1) (soft alpha)."""
    from ..body.texture import load_uv_texture
    from ..capture.real import load_frame0_fit
    from ..registry import build

    mesh = load_frame0_fit(assets_root)
    if "uvs" not in mesh or "uv_faces" not in mesh:
        raise ValueError("the MAMMAL fit OBJ has no UVs: cannot texture it")
    tex = torch.from_numpy(load_uv_texture(texture)).float()
    renderer = build("renderer", "mesh", soft_silhouette=True, background=tuple(background))
    out = renderer(torch.from_numpy(mesh["vertices"]).float(), torch.from_numpy(mesh["faces"]).long(), cameras,
                   uvs=torch.from_numpy(mesh["uvs"]).float(), uv_faces=torch.from_numpy(mesh["uv_faces"]).long(),
                   texture=tex)
    return {"rgb": out["rgb"].clamp(0, 1), "mask": out["alpha"]}


@torch.no_grad()
def render_avatar_views(avatar, seq: CaptureSequence, cam_ids: Sequence[int], frame: int = 0) -> Dict[str, Tensor]:
    """The avatar driven by the capture's Ψ of ``frame``, rendered in ``cam_ids``: rgb (V,H,W,3), mask (V,H,W,1)."""
    params = seq.frame(frame)["params"]
    out = avatar.render(params, seq.cameras[list(cam_ids)])
    return {"rgb": out["rgb"].clamp(0, 1), "mask": out["mask"]}


def score_holdout(pred: Dict[str, Tensor], gt_rgb: Tensor, gt_mask: Tensor) -> List[Dict[str, Optional[float]]]:
    """Per view {psnr, ssim, iou} of a render (rgb (V,H,W,3), mask (V,H,W,1)) against the ground truth."""
    sc = score_views(pred["rgb"], pred["mask"], gt_rgb, gt_mask)
    return [{k: sc[k][v] for k in ("psnr", "ssim", "iou")} for v in range(gt_rgb.shape[0])]


def comparison_picture(rows: List[Sequence[Tensor]], path: Path) -> None:
    """One row per held-out view of (H,W,3) images (e.g. avatar | textured mesh | real), saved as PNG."""
    from ..utils.images import save_png, tile_grid

    save_png(Path(path), tile_grid([list(r) for r in rows]))


__all__ = ["comparison_picture", "masked_ground_truth", "render_avatar_views", "render_textured_mesh",
           "score_holdout"]
