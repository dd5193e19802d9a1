"""Training targets at the render resolution: camera batches, image resizing, random pixel batches."""

from __future__ import annotations

from typing import Dict, List, Optional, Tuple

import torch
import torch.nn.functional as F
from torch import Tensor

from ..errors import ConfigError
from ..cameras import Cameras
from ..data.dataset import cameras_from_sample
from ..data.targets import TARGET_KEYS, resize_targets  # noqa: F401  (shared with evaluation)


def target_cameras(batch: Dict[str, Tensor], resolution: Optional[int] = None) -> List[Cameras]:
    """B ``Cameras`` of V target views each, resized to ``resolution``² when given."""
    b = batch["input_rgb"].shape[0]
    cams = [cameras_from_sample(batch, "target", i) for i in range(b)]
    if resolution is not None:
        cams = [c.resized(resolution, resolution) for c in cams]
    return cams


def sample_pixels(b: int, v: int, h: int, w: int, n: int, generator: Optional[torch.Generator] = None,
                  device=None, mask: Optional[Tensor] = None, fg_fraction: float = 0.0,
                  dilate: int = 2) -> Tuple[Tensor, Tensor]:
    """n random pixels per view: (B,V,n,2) pixel-centre coordinates and (B,V,n) flat indices.

    With a target ``mask`` (B,V,H,W,1) and ``fg_fraction`` > 0, that fraction of the draws comes
    from the (dilated) silhouette: the mouse covers a small part of each view, and uniform rays
    spend most of the step on empty background.
    """
    if mask is None or fg_fraction <= 0:
        idx = torch.randint(0, h * w, (b, v, n), generator=generator, device=device)
    else:
        m = mask.reshape(b * v, 1, h, w).float()
        if dilate > 0:
            m = F.max_pool2d(m, 2 * dilate + 1, stride=1, padding=dilate)
        m = (m.reshape(b * v, h * w) > 0.5).float()
        uniform = torch.full_like(m, 1.0 / (h * w))
        fg = m / m.sum(-1, keepdim=True).clamp_min(1.0)
        weights = (1 - fg_fraction) * uniform + fg_fraction * torch.where(m.sum(-1, keepdim=True) > 0, fg, uniform)
        idx = torch.multinomial(weights, n, replacement=True, generator=generator).reshape(b, v, n)
    xy = torch.stack([(idx % w).float() + 0.5, (idx // w).float() + 0.5], -1)
    return xy, idx


def sample_patches(b: int, v: int, h: int, w: int, size: int, stride: int = 1,
                   generator: Optional[torch.Generator] = None, device=None, mask: Optional[Tensor] = None,
                   fg_fraction: float = 0.0) -> Tuple[Tensor, Tensor]:
    """One size×size patch of pixels ``stride`` apart per view: (B,V,size²,2) pixel centres and
    (B,V,size²) flat indices, row-major (reshape the renders to (B,V,size,size,C)).

    The patch centre is drawn like :func:`sample_pixels` draws a ray (``fg_fraction`` of the draws
    from the dilated silhouette), then the window is shifted to lie inside the image. Whole patches
    let image-space losses (SSIM, LPIPS) train on random crops instead of whole renders.
    """
    extent = (size - 1) * stride + 1
    if size < 1 or stride < 1 or extent > min(h, w):
        raise ConfigError(f"patch {size}x{size} at stride {stride} spans {extent} px, which does not fit "
                          f"a {h}x{w} target (need 1 <= size, 1 <= stride, (size-1)*stride+1 <= {min(h, w)})")
    _, centre = sample_pixels(b, v, h, w, 1, generator=generator, device=device, mask=mask, fg_fraction=fg_fraction)
    c = torch.stack([centre[..., 0] % w, centre[..., 0] // w], -1)  # (B,V,2) column, row
    hi = torch.tensor([w - extent, h - extent], device=c.device)
    x0y0 = (c - extent // 2).clamp(min=0).minimum(hi)  # (B,V,2)
    steps = torch.arange(size, device=c.device) * stride
    gy, gx = torch.meshgrid(steps, steps, indexing="ij")
    x = x0y0[..., 0, None] + gx.reshape(1, 1, -1)
    y = x0y0[..., 1, None] + gy.reshape(1, 1, -1)
    xy = torch.stack([x.float() + 0.5, y.float() + 0.5], -1)
    return xy, y * w + x


def gather_pixels(images: Dict[str, Tensor], idx: Tensor) -> Dict[str, Tensor]:
    """(B,V,H,W,C) images at flat pixel indices (B,V,n) -> (B,V,n,1,C) 'images' (n×1)."""
    out = {}
    for k, x in images.items():
        b, v, h, w, c = x.shape
        flat = x.reshape(b, v, h * w, c)
        out[k] = torch.gather(flat, 2, idx.unsqueeze(-1).expand(-1, -1, -1, c)).unsqueeze(3)
    return out


def flatten_views(d: Dict[str, Tensor]) -> Dict[str, Tensor]:
    """(B,V,H,W,C) -> (B·V,H,W,C) for every entry (loss terms and metrics see plain image batches)."""
    return {k: x.reshape(-1, *x.shape[2:]) for k, x in d.items() if torch.is_tensor(x) and x.dim() == 5}


def surface_samples(batch: Dict[str, Tensor], n: int, keys: Tuple[str, ...] = ("rgb", "embedding"),
                    generator: Optional[torch.Generator] = None) -> Tuple[Tensor, Tensor]:
    """n random foreground pixels of the target views of each scene, lifted onto the surface with
    the target depth: (B, n, 3) scene-frame points and (B, n, C) their target colours (``keys``
    present in the batch, concatenated: RGB, then the embedding). Every scene's targets must show
    foreground (the dense-view data's always do)."""
    from ..metrics.embedding import unproject_depth

    b, v, h, w, _ = batch["target_depth"].shape
    cams = target_cameras(batch)
    points, colours = [], []
    for i in range(b):
        X = unproject_depth(batch["target_depth"][i], cams[i]).reshape(-1, 3)
        fg = (batch["target_mask"][i].reshape(-1) > 0.5).nonzero()[:, 0]
        if fg.numel() == 0:
            raise ValueError(f"surface samples: the target views of scene {i} of the batch show no foreground")
        pick = fg[torch.randint(fg.numel(), (int(n),), generator=generator, device="cpu").to(fg.device)]
        c = torch.cat([batch[f"target_{k}"][i].reshape(v * h * w, -1) for k in keys if f"target_{k}" in batch], -1)
        points.append(X[pick])
        colours.append(c[pick])
    return torch.stack(points), torch.stack(colours)
