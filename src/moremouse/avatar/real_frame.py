"""The avatar on the real frame 0 (issue #13 §3): the textured-mesh reference and the held-out scoring.

The reference is the MAMMAL fit mesh of the frame (``mouse_frame0.obj``, DANNCE world mm) with MAMMAL's
UVs and the real UV texture (``body/texture.py`` ``real``, rows flipped on loading), rendered unlit with
the project's mesh renderer in the held-out camera. Both the avatar and the reference are scored like
:mod:`moremouse.avatar.evaluate` (PSNR / SSIM on the ground-truth mask's bounding box, IoU of the
rendered opacity > 0.5) against the real image with its background removed (black).

Caveats (the data, not the code): the capture's masks are the same fit mesh projected through the
calibration, so the reference's IoU is about 1 by construction; and the real UV texture was baked by
its authors from real frames, presumably including the held-out view. :func:`bake_texture` makes the
leak-free reference: the same mesh with a texture baked here from the training views only.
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


def fit_mesh(assets_root=None) -> Dict[str, Tensor]:
    """The frame-0 MAMMAL fit as tensors: vertices (DANNCE world mm), faces, uvs, uv_faces."""
    from ..capture.real import load_frame0_fit

    mesh = load_frame0_fit(assets_root)
    if "uvs" not in mesh or "uv_faces" not in mesh:
        raise ValueError("the MAMMAL fit OBJ has no UVs: cannot texture it")
    return {"vertices": torch.from_numpy(mesh["vertices"]).float(), "faces": torch.from_numpy(mesh["faces"]).long(),
            "uvs": torch.from_numpy(mesh["uvs"]).float(), "uv_faces": torch.from_numpy(mesh["uv_faces"]).long()}


@torch.no_grad()
def bake_texture(mesh: Dict[str, Tensor], cameras, images: Tensor, masks: Tensor, size: int = 512,
                 depth_tol_mm: float = 1.0) -> Tensor:
    """A UV texture (size,size,3), v up, baked from views: each texel's surface point is projected into
    every view where it is in front (its depth within ``depth_tol_mm`` of the mesh's depth there) and
    inside the mask, and takes the mean colour weighted by the cosine between its normal and the view
    ray. Texels no view sees take the mean of the seen ones.

    Args:
        mesh: vertices (V,3) (world mm, as the cameras), faces (F,3), uvs (T,2), uv_faces (F,3).
        cameras: the V views; images (V,H,W,3), masks (V,H,W,1) at the cameras' size.
    """
    import torch.nn.functional as F

    from ..registry import build
    from ..render.mesh import vertex_normals
    from .uv_layout import build_uv_layout

    verts, faces = mesh["vertices"], mesh["faces"]
    lay = build_uv_layout(verts, faces, mesh["uvs"], mesh["uv_faces"], torch.ones(len(verts), 1), size)
    pts = lay.mu0[~lay.fallback]
    vn = vertex_normals(verts[None], faces)[0]
    nrm = F.normalize(torch.einsum("nk,nkc->nc", lay.bary[~lay.fallback], vn[lay.vert_idx[~lay.fallback]]), dim=-1)
    depth = build("renderer", "mesh", soft_silhouette=False)(verts, faces, cameras)["depth"]  # (V,H,W,1)
    H, W = images.shape[1:3]
    uv, z = cameras.project(pts)  # (V,N,2), (V,N)
    grid = torch.stack([uv[..., 0] / W * 2 - 1, uv[..., 1] / H * 2 - 1], -1)[:, :, None]  # (V,N,1,2)
    planes = torch.cat([images.float(), masks.float(), depth.float()], -1).permute(0, 3, 1, 2)  # (V,5,H,W)
    look = F.grid_sample(planes, grid, mode="bilinear", align_corners=False)[..., 0].transpose(1, 2)  # (V,N,5)
    col, m, d_ref = look[..., :3], look[..., 3], look[..., 4]
    cos = (nrm[None] * F.normalize(cameras.centers[:, None] - pts[None], dim=-1)).sum(-1)  # (V,N)
    w = ((d_ref > 0) & ((z - d_ref).abs() < depth_tol_mm) & (m > 0.5) & (cos > 0)).float() * cos.clamp_min(0)
    acc, wsum = (w[..., None] * col).sum(0), w.sum(0)[:, None]
    seen = wsum[:, 0] > 0
    mean = acc[seen].sum(0) / wsum[seen].sum().clamp_min(1e-8) if bool(seen.any()) else pts.new_full((3,), 0.5)
    colors = torch.where(seen[:, None], acc / wsum.clamp_min(1e-8), mean)
    tex = mean.expand(size * size, 3).clone()
    tex[lay.pixel[~lay.fallback]] = colors
    return tex.reshape(size, size, 3).clamp(0, 1)


@torch.no_grad()
def render_textured_mesh(cameras, assets_root=None, texture="real",
                         background: Sequence[float] = (0.0, 0.0, 0.0),
                         mesh: Optional[Dict[str, Tensor]] = None) -> Dict[str, Tensor]:
    """The frame-0 MAMMAL fit mesh (``mesh``, as :func:`fit_mesh` returns it; None: read it) with
    ``texture`` (a :data:`MAMMAL_UV_TEXTURES` name, a path, or an (H,W,3) tensor, v up), rendered in
    ``cameras``. Returns rgb (V,H,W,3) over ``background`` and mask (V,H,W,1) (soft alpha)."""
    from ..body.texture import load_uv_texture
    from ..registry import build

    mesh = fit_mesh(assets_root) if mesh is None else mesh
    tex = texture.float() if torch.is_tensor(texture) else torch.from_numpy(load_uv_texture(texture)).float()
    renderer = build("renderer", "mesh", soft_silhouette=True, background=tuple(background))
    out = renderer(mesh["vertices"], mesh["faces"], cameras, uvs=mesh["uvs"], uv_faces=mesh["uv_faces"], texture=tex)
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


__all__ = ["bake_texture", "comparison_picture", "fit_mesh", "masked_ground_truth", "render_avatar_views",
           "render_textured_mesh", "score_holdout"]
