"""Triplane-Gaussian renderer (registry kind ``volume_renderer``, key ``triplane_gaussians``).

The analogue of Triplane-Gaussian ("Triplane Meets Gaussian Splatting", Zou et al., CVPR 2024) in
this framework: MoReMouseNet's encoder and triplane decoder are unchanged; this renderer owns the
point decoder (:class:`~moremouse.models.point_decoder.PointDecoder`, which reads the image tokens
that :meth:`MoReMouseNet.encode` attaches to the triplanes, see :data:`TOKENS_ATTR`) and calls the
model's field, which must be the Gaussian head ``gaussian_mlp``
(:mod:`moremouse.models.gaussian_head`), at every point. The Gaussians (mean = point + offset) are
splatted by the project's splatter (registry kind ``splatter``, key ``gaussians``: the pure-torch
tile rasteriser on the CPU, gsplat on CUDA when installed) into every target camera.

Outputs: the NeRF renderer's keys and conventions (channel-last; (B,V,H,W,k) for whole views,
(B,V,R,k) for a pixel batch): rgb (…,3) over the background; embedding (…,E) over the same
background when E = 3, over 0 otherwise (absent when E = 0); opacity (…,1) = Σ w; depth (…,1) =
Σ w·z, camera z *not* divided by the opacity (0 where empty); distance (…,1) = Σ w·t along the
unit ray; normal (…,3), only with ``normals=True``: Σ w·n with n each Gaussian's shortest axis
turned towards the camera, world coordinates, not renormalised. Lens distortion is ignored (the
splatter is pinhole), unlike the NeRF renderer, which bends its rays.

Pixel batches (``pixels`` (V,R,2) / (B,V,R,2), pixel centres x + 0.5 as ``sample_pixels`` /
``sample_patches`` draw them): a splatter renders images, so each scene renders the window that
bounds its pixels in every view (the cameras' principal points shifted; ``crop_pixels: true``,
default) or the whole views (``crop_pixels: false``), then gathers the pixels. The window equals
the whole view at those pixels except for Gaussians whose centre lies more than 15% of the window
outside it, whose footprint the splatter's frustum-clamped Jacobian then computes differently
(``render/gaussians/projection.py``); ``crop_pixels: false`` is exact.
"""

from __future__ import annotations

import inspect
from typing import Dict, Optional, Sequence, Tuple, Union

import torch
from torch import Tensor, nn

from ..cameras import Cameras
from ..errors import ConfigError
from ..geometry.rotations import quat_to_matrix
from ..registry import build_from_cfg, register
from ..utils.config import plain_dict
from ..utils.images import background_color
from .gaussian_head import GAUSSIAN_HEADS
from .nerf_renderer import CameraBatch, background_tensor, batch_cameras_pixels, composite_background
from .point_decoder import PointDecoder
from .reconstructor import TOKENS_ATTR


@register("volume_renderer", "triplane_gaussians")
class TriplaneGaussianRenderer(nn.Module):
    """Point decoder + Gaussian splatting of the field's Gaussians.

    Args:
        context_dim, triplane_channels: image-token width and triplane channels, filled by
            MoReMouseNet from its encoder and decoder when omitted.
        radius: half-size of the triplane cube (the field's radius).
        point_decoder: options of :class:`~moremouse.models.point_decoder.PointDecoder`
            (num_points, width, num_layers, num_heads, head_dim, upsample, up_width, up_step,
            extent, init_radius, seed).
        splatter: ``{name: gaussians, backend: auto | torch | gsplat, tile_size, ...}`` (kind
            ``splatter``); background: 'white' | 'black' | [r, g, b].
        crop_pixels: render a pixel batch's bounding window (true) or the whole views (false).
        normals: render normals by default.
    """

    def __init__(self, context_dim: int, triplane_channels: int, radius: float = 0.87,
                 point_decoder: Optional[dict] = None, splatter: Optional[dict] = None,
                 background: Union[str, Sequence[float]] = "white", crop_pixels: bool = True, normals: bool = False):
        super().__init__()
        self.radius = float(radius)
        opts = plain_dict(point_decoder or {})
        known = [p for p in inspect.signature(PointDecoder).parameters
                 if p not in ("context_dim", "triplane_channels", "radius")]
        unknown = sorted(set(opts) - set(known))
        if unknown:
            raise ConfigError(f"model.renderer.point_decoder: unknown option{'s' if len(unknown) > 1 else ''} "
                              f"{', '.join(unknown)}; options: {', '.join(known)}")
        self.points = PointDecoder(int(context_dim), int(triplane_channels), self.radius, **opts)
        self.splatter = build_from_cfg("splatter", plain_dict(splatter or {"name": "gaussians"}))
        if getattr(self.splatter, "background", None) is not None:
            raise ConfigError("triplane_gaussians composites the background itself: set model.renderer.background, "
                              "not model.renderer.splatter.background")
        self.background = background_color(background)
        self.crop_pixels, self.normals = bool(crop_pixels), bool(normals)

    @property
    def num_gaussians(self) -> int:
        return self.points.num_points

    def gaussians(self, field: nn.Module, triplanes: Tensor) -> Dict[str, Tensor]:
        """The Gaussians of each scene: means (B,N,3), rotation (B,N,4) unit wxyz, scale (B,N,3),
        opacity (B,N,1), features (B,N,3+E) in [0,1], points (B,N,3) (the decoded points)."""
        tokens = getattr(triplanes, TOKENS_ATTR, None)
        if tokens is None:
            raise ValueError("the triplane_gaussians renderer reads the image tokens: render the triplanes exactly "
                             "as MoReMouseNet.encode() returned them")
        points = self.points(tokens, triplanes)
        g = field(triplanes, points, heads=list(GAUSSIAN_HEADS))
        missing = [k for k in GAUSSIAN_HEADS if k not in g]
        if missing:
            raise ConfigError(f"volume_renderer triplane_gaussians needs the Gaussian head field (model.field.name: "
                              f"gaussian_mlp); the field returned no {missing}")
        g = {k: v.float() for k, v in g.items()}
        g["points"] = points.float()
        g["means"] = points + g.pop("offset")
        return g

    def forward(self, field: nn.Module, triplanes: Tensor, cameras: CameraBatch, pixels: Optional[Tensor] = None,
                background: Optional[Sequence[float]] = None, normals: Optional[bool] = None) -> Dict[str, Tensor]:
        """Render V views of each of the B scenes; see the module doc for ``pixels`` and the outputs.

        triplanes (B,3,C,H,W) from ``MoReMouseNet.encode``; cameras: one ``Cameras`` of V views or B
        of them; pixels: None, (V,R,2) or (B,V,R,2)."""
        b = triplanes.shape[0]
        cams, _, pixels = batch_cameras_pixels(cameras, b, pixels)
        normals = self.normals if normals is None else normals
        bg = background_tensor(background, self.background, torch.float32, triplanes.device)
        g = self.gaussians(field, triplanes)  # under autocast the networks may run in half precision
        with torch.autocast(triplanes.device.type, enabled=False):  # the splatting runs in float32
            outs = [self._render_scene({k: x[i] for k, x in g.items()}, cams[i].to(triplanes.device, torch.float32),
                                       None if pixels is None else pixels[i].float(), normals) for i in range(b)]
        out = {k: torch.stack([o[k] for o in outs]) for k in outs[0]}
        return composite_background(out, bg)

    # -- one scene ----------------------------------------------------------------------------
    def _render_scene(self, g: Dict[str, Tensor], cams: Cameras, pixels: Optional[Tensor],
                      normals: bool) -> Dict[str, Tensor]:
        """Gaussians of one scene ({k: (N, k)}), V cameras, pixels (V,R,2) or None -> premultiplied
        features, opacity, depth, distance (+ normal): (V,H,W,k) or (V,R,k)."""
        if pixels is None:
            return self._splat(g, cams, normals)
        if self.crop_pixels:
            window, offset = pixel_window(cams, pixels)
        else:
            window, offset = cams, torch.zeros(len(cams), 2, dtype=torch.long, device=pixels.device)
        img = self._splat(g, window, normals)
        idx = gather_index(pixels, offset, window.width, window.height)  # (V, R)
        return {k: torch.gather(x.reshape(len(cams), -1, x.shape[-1]), 1, idx.unsqueeze(-1).expand(-1, -1, x.shape[-1]))
                for k, x in img.items()}

    def _splat(self, g: Dict[str, Tensor], cams: Cameras, normals: bool) -> Dict[str, Tensor]:
        """Whole images (V,H,W,k) of one scene's Gaussians in ``cams``."""
        args = (g["means"], g["rotation"], g["scale"], g["opacity"][:, 0])
        feats = g["features"]
        if normals:  # per view: each Gaussian's shortest axis, turned towards that camera
            axes = _normal_axes(g["rotation"], g["scale"])
            views = []
            for j in range(len(cams)):
                c = cams[j]
                n = axes * torch.sign(((c.centers[0] - g["means"]) * axes).sum(-1, keepdim=True) + 1e-12)
                views.append(self.splatter(*args, torch.cat([feats, n], -1), c))
            res = {k: torch.cat([r[k] for r in views]) for k in ("colors", "alpha", "depth")}
        else:
            res = self.splatter(*args, feats, cams)
        colors, alpha = res["colors"], res["alpha"]
        z = res["depth"] * alpha  # Σ w z (the splatter returns Σ w z / Σ w)
        f = feats.shape[-1]
        out = {"features": colors[..., :f], "opacity": alpha, "depth": z, "distance": z * _ray_stretch(cams)}
        if normals:
            out["normal"] = colors[..., f:f + 3]
        return out


def _normal_axes(quats: Tensor, scales: Tensor) -> Tensor:
    """(N,4) wxyz, (N,3) -> (N,3) unit world direction of each Gaussian's shortest axis."""
    R = quat_to_matrix(quats)  # columns: the Gaussian's axes in world coordinates
    k = scales.argmin(-1)
    return torch.gather(R, 2, k.view(-1, 1, 1).expand(-1, 3, 1))[..., 0]


def _ray_stretch(cams: Cameras) -> Tensor:
    """(V,H,W,1) |K⁻¹ (x+½, y+½, 1)|: distance along the unit ray per unit of camera z."""
    ys, xs = torch.meshgrid(torch.arange(cams.height, dtype=cams.K.dtype, device=cams.K.device) + 0.5,
                            torch.arange(cams.width, dtype=cams.K.dtype, device=cams.K.device) + 0.5, indexing="ij")
    pix = torch.stack([xs, ys, torch.ones_like(xs)], -1).reshape(1, -1, 3)
    d = torch.einsum("vij,vpj->vpi", torch.linalg.inv(cams.K), pix.expand(len(cams), -1, -1))
    return d.norm(dim=-1).reshape(len(cams), cams.height, cams.width, 1)


def _integer_pixels(pixels: Tensor) -> Tensor:
    """(V,R,2) pixel centres x + 0.5 -> (V,R,2) integer pixel indices; anything else is refused."""
    ij = torch.floor(pixels)
    if (pixels - ij - 0.5).abs().max() > 1e-4:
        raise ValueError("triplane_gaussians renders pixel batches at pixel centres only (x + 0.5, as "
                         "sample_pixels / sample_patches draw them); got off-centre coordinates")
    return ij.long()


def pixel_window(cams: Cameras, pixels: Tensor) -> Tuple[Cameras, Tensor]:
    """The V cameras cropped to one window size that bounds each view's pixels (V,R,2): cameras
    with shifted principal points and the (V,2) integer offsets (x0, y0) of their windows."""
    ij = _integer_pixels(pixels)
    lo, hi = ij.amin(1), ij.amax(1)  # (V, 2)
    w, h = (int(x) for x in (hi - lo + 1).amax(0).tolist())
    K = cams.K.clone()
    K[:, 0, 2] -= lo[:, 0].to(K)
    K[:, 1, 2] -= lo[:, 1].to(K)
    window = Cameras(K, cams.R, cams.t, w, h, dist=cams.dist, names=list(cams.names), near=cams.near, far=cams.far)
    return window, lo


def gather_index(pixels: Tensor, offset: Tensor, width: int, height: int) -> Tensor:
    """(V,R) flat indices into (V, height·width) images of the pixels (V,R,2) seen from windows at
    integer ``offset`` (V,2)."""
    ij = _integer_pixels(pixels) - offset[:, None, :]
    if (ij < 0).any() or (ij[..., 0] >= width).any() or (ij[..., 1] >= height).any():
        raise ValueError(f"pixels fall outside the {width}x{height} rendered views")
    return ij[..., 1] * width + ij[..., 0]


__all__ = ["TriplaneGaussianRenderer", "TOKENS_ATTR", "gather_index", "pixel_window"]
