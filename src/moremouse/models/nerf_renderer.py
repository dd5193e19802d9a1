"""Triplane NeRF volume renderer (registry kind ``volume_renderer``, key ``nerf``).

Outputs (channel-last, leading dims (B, V, H, W) for full images or (B, V, R) for a pixel batch):
    rgb (…,3) composited over the background; embedding (…,E) (key absent when E = 0), composited
    over the same background when E = 3 and over 0 otherwise; opacity (…,1) = Σ w;
    depth (…,1) = Σ w·z, the expected *camera-z* depth (0 where empty: not divided by opacity, so
    it matches z-buffer depth maps inside the mask); distance (…,1) = Σ w·t, the same along the
    unit ray; normal (…,3) (only when normals are requested) = Σ w·n with n = -∇σ_raw/|∇σ_raw| by
    autograd, in world coordinates, not renormalised (background 0).
"""

from __future__ import annotations

import contextlib
from typing import Dict, List, Optional, Sequence, Tuple, Union

import torch
import torch.nn.functional as F
from torch import Tensor, nn
from torch.utils.checkpoint import checkpoint

from ..cameras import Cameras
from ..registry import register
from .activations import density_activation as get_density_activation
from .rays import composite_weights, ray_sphere_intersect, sample_along_rays

BACKGROUNDS = {"white": (1.0, 1.0, 1.0), "black": (0.0, 0.0, 0.0)}
CameraBatch = Union[Cameras, Sequence[Cameras]]


def background_color(bg: Union[str, Sequence[float], Tensor]) -> Tuple[float, float, float]:
    """'white' | 'black' | (r, g, b) in [0, 1] -> an RGB triple."""
    if isinstance(bg, str):
        if bg not in BACKGROUNDS:
            raise ValueError(f"background must be one of {sorted(BACKGROUNDS)} or an RGB triple, got {bg!r}")
        return BACKGROUNDS[bg]
    vals = [float(v) for v in (bg.tolist() if isinstance(bg, Tensor) else bg)]
    if len(vals) != 3:
        raise ValueError(f"background colour must have 3 values, got {vals}")
    return tuple(vals)  # type: ignore[return-value]


@register("volume_renderer", "nerf")
class NeRFRenderer(nn.Module):
    """Args (paper in brackets):
        radius: sampling sphere [0.87]; num_samples: per ray [128]; density_bias [-1.0];
        density_activation [trunc_exp]; background: 'white' | 'black' | [r, g, b];
        chunk_size: rays per batch element per field call (bounds memory at any resolution);
        normals: render normals by default (costly: one extra backward through the field);
        checkpoint: recompute each chunk in backward (bounds training memory; ignored with normals).
    Stratified sampling is used in training mode, bin midpoints in eval mode. Samples lie on the
    ray segment inside the sphere (``Cameras.near``/``far`` are not used).
    """

    def __init__(self, radius: float = 0.87, num_samples: int = 128, density_bias: float = -1.0,
                 density_activation: str = "trunc_exp", background: Union[str, Sequence[float]] = "white",
                 chunk_size: int = 8192, normals: bool = False, checkpoint: bool = False):
        super().__init__()
        if num_samples < 1 or chunk_size < 1:
            raise ValueError(f"num_samples and chunk_size must be >= 1, got {num_samples}, {chunk_size}")
        self.radius, self.num_samples, self.density_bias = float(radius), int(num_samples), float(density_bias)
        self.activation_name = density_activation
        self.activation = get_density_activation(density_activation)
        self.background = background_color(background)
        self.chunk_size, self.normals, self.checkpoint = int(chunk_size), bool(normals), bool(checkpoint)

    # -- rays -----------------------------------------------------------------------------------
    def render_rays(self, field: nn.Module, triplanes: Tensor, origins: Tensor, dirs: Tensor,
                    background: Optional[Sequence[float]] = None, normals: Optional[bool] = None,
                    stratified: Optional[bool] = None) -> Dict[str, Tensor]:
        """Render rays of unit direction. origins, dirs: (B, N, 3) -> dict of (B, N, k)
        (``distance`` instead of ``depth``: camera z needs the cameras, see :meth:`forward`)."""
        normals = self.normals if normals is None else normals
        stratified = self.training if stratified is None else stratified
        bg = torch.tensor(background_color(self.background if background is None else background),
                          dtype=origins.dtype, device=origins.device)
        t_near, t_far, hit = ray_sphere_intersect(origins, dirs, self.radius)
        t, delta = sample_along_rays(t_near, t_far, self.num_samples, stratified)  # (B, n, S)
        args = (triplanes, origins, dirs, t, delta, hit)
        if self.checkpoint and not normals and torch.is_grad_enabled() and self.training:
            out = checkpoint(self._integrate, field, *args, False, use_reentrant=False)
        else:
            out = self._integrate(field, *args, normals)
        opacity = out["opacity"]
        feats = out.pop("features")
        out["rgb"] = feats[..., :3] + (1 - opacity) * bg
        if feats.shape[-1] > 3:
            emb_bg = bg if feats.shape[-1] == 6 else torch.zeros_like(bg[:1])
            out["embedding"] = feats[..., 3:] + (1 - opacity) * emb_bg
        return out

    def _integrate(self, field: nn.Module, triplanes: Tensor, origins: Tensor, dirs: Tensor, t: Tensor,
                   delta: Tensor, hit: Tensor, normals: bool) -> Dict[str, Tensor]:
        b, n, s = t.shape
        pts = (origins.unsqueeze(2) + t.unsqueeze(-1) * dirs.unsqueeze(2)).reshape(b, n * s, 3)
        with torch.enable_grad() if normals else contextlib.nullcontext():
            if normals:
                pts = pts.detach().requires_grad_(True)
            f = field(triplanes, pts, heads=["density", "features"])
            raw = f["density"].view(b, n, s)
            grad = None
            if normals:
                # create_graph only in training, where normal losses may need to backpropagate
                (grad,) = torch.autograd.grad(raw.sum(), pts, create_graph=self.training and torch.is_grad_enabled())
        sigma = self.activation(raw + self.density_bias) * hit.unsqueeze(-1)
        w = composite_weights(sigma, delta).unsqueeze(-1)  # (B, n, S, 1)
        out = {
            "features": (w * f["features"].view(b, n, s, -1)).sum(2),
            "opacity": w.sum(2),
            "distance": (w * t.unsqueeze(-1)).sum(2),
        }
        if grad is not None:
            nrm = -F.normalize(grad.view(b, n, s, 3), dim=-1, eps=1e-12)
            out["normal"] = (w * nrm).sum(2)
        return out

    # -- cameras --------------------------------------------------------------------------------
    def forward(self, field: nn.Module, triplanes: Tensor, cameras: CameraBatch, pixels: Optional[Tensor] = None,
                background: Optional[Sequence[float]] = None, normals: Optional[bool] = None) -> Dict[str, Tensor]:
        """Render V views of each of the B triplanes.

        Args:
            triplanes: (B, 3, C, H, W).
            cameras: one ``Cameras`` of V views used for every batch element, or B of them.
            pixels: None (every pixel) or pixel coordinates (V, R, 2) / (B, V, R, 2) in OpenCV
                convention (centre of the top-left pixel = (0.5, 0.5) as in ``Cameras.pixel_rays``).
        Returns:
            dict of (B, V, H, W, k) images, or (B, V, R, k) for a pixel batch (see module doc).
        """
        b = triplanes.shape[0]
        cams = _per_batch(cameras, b)
        v = len(cams[0])
        if pixels is not None and pixels.dim() == 3:
            pixels = pixels.unsqueeze(0).expand(b, -1, -1, -1)
        if pixels is not None and (pixels.dim() != 4 or pixels.shape[:2] != (b, v) or pixels.shape[-1] != 2):
            raise ValueError(f"pixels must be (V,R,2) or (B,V,R,2) with B={b}, V={v}; got {tuple(pixels.shape)}")
        # rays stay at least float32 when the triplanes are half precision (autocast)
        dtype = torch.promote_types(triplanes.dtype, torch.float32)
        rays = [c.to(triplanes.device, dtype).pixel_rays(None if pixels is None else pixels[i].to(dtype))
                for i, c in enumerate(cams)]
        origins = torch.stack([r[0] for r in rays])  # (B, V, R, 3)
        dirs = torch.stack([r[1] for r in rays])
        axis = torch.stack([c.R[:, 2].to(triplanes.device, dtype) for c in cams])  # (B, V, 3) optical axes
        r = origins.shape[2]
        chunks: List[Dict[str, Tensor]] = []
        flat_o, flat_d = origins.reshape(b, v * r, 3), dirs.reshape(b, v * r, 3)
        for s in range(0, v * r, self.chunk_size):
            chunks.append(self.render_rays(field, triplanes, flat_o[:, s:s + self.chunk_size],
                                           flat_d[:, s:s + self.chunk_size], background, normals))
        out = {k: torch.cat([c[k] for c in chunks], 1).view(b, v, r, -1) for k in chunks[0]}
        out["depth"] = out["distance"] * (dirs * axis.unsqueeze(2)).sum(-1, keepdim=True)
        if pixels is None:
            h, w = cams[0].height, cams[0].width
            out = {k: x.view(b, v, h, w, -1) for k, x in out.items()}
        return out


def _per_batch(cameras: CameraBatch, b: int) -> List[Cameras]:
    if isinstance(cameras, Cameras):
        return [cameras] * b
    cams = list(cameras)
    if len(cams) != b or not all(isinstance(c, Cameras) for c in cams):
        raise ValueError(f"cameras must be one Cameras or a sequence of {b} Cameras (one per batch element)")
    if len({len(c) for c in cams}) != 1 or len({(c.width, c.height) for c in cams}) != 1:
        raise ValueError("every batch element needs the same number of views and image size")
    return cams
