"""Projective lifting of image patch features onto the triplane query tokens (not in the paper).

Every triplane cell is a line through the cube along its plane's normal; projected through the
input camera (preprocessed intrinsics A·K, so the preprocessing zoom is undone exactly, and the
camera's pose in the model frame: rotation I in the ``input_view`` frame, the input camera's own
rotation in the ``world`` frame) that line covers known image patches. The lift averages the patch
features found along it and adds a linear map of them to the cell's learned query token (and,
with ``project_skip``, to the output triplane). The transformer still cross-attends to every
token; the lift only removes the need to learn where to look.

Why (measured, see docs/results.md): the tiny LRM trained from random init on the CPU learned one mean
mouse and an input-independent triplane — its learned queries converged to a constant and its
cross-attention carried almost no image information. ``model=paper`` keeps the paper's
architecture (``lift: none``). In the ``world`` frame the lift makes the network depend on the
input camera's pose in the canonical frame, which the paper's network infers from the image.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor, nn

#: ``none``; ``project``: lifted patch features added to the decoder's query tokens;
#: ``project_skip``: also added (through their own projection) to the output triplanes, past the
#: transformer; ``project_pixels``: as ``project_skip`` with the output planes' features lifted
#: from a shallow convolutional map of the input pixels instead of the patch tokens;
#: ``pixel_aligned``: as ``project``, and every field query also gets the pixel features at its
#: projection into the input image (PixelNeRF-style)
LIFTS = ("none", "project", "project_skip", "project_pixels", "pixel_aligned")


def plane_token_centres(plane_size: int, radius: float, device=None) -> Tensor:
    """(P,) centres of P cells spanning [-radius, radius] (grid_sample, align_corners=False)."""
    i = torch.arange(plane_size, dtype=torch.float32, device=device)
    return (2.0 * (i + 0.5) / plane_size - 1.0) * radius


def project_points(points: Tensor, K: Tensor, R: Tensor, t: Tensor) -> Tensor:
    """Pixels of model-frame points: (B, N, 3) seen by B cameras (K, R, t) of shapes (B,3,3),
    (B,3,3), (B,3) (X_cam = R X + t) -> (B, N, 2) continuous pixel coordinates
    (:meth:`moremouse.cameras.Cameras.project`, no distortion)."""
    from ..cameras import Cameras

    return Cameras(K, R, t, 1, 1).project(points, distort=False)[0]


def plane_points(plane_size: int, radius: float, depth_samples: int, device=None) -> Tensor:
    """(3, P·P, D, 3) points: for each plane's cell (row, col), D points along the plane normal.

    Plane 0 = xy (rows y, cols x), 1 = xz (rows z, cols x), 2 = yz (rows z, cols y), as in
    :func:`moremouse.models.field.sample_triplanes`."""
    s = plane_token_centres(plane_size, radius, device)
    d = plane_token_centres(depth_samples, radius, device)
    rows, cols, depth = torch.meshgrid(s, s, d, indexing="ij")  # (P, P, D)
    planes = [torch.stack([cols, rows, depth], -1), torch.stack([cols, depth, rows], -1),
              torch.stack([depth, cols, rows], -1)]
    return torch.stack(planes, 0).reshape(3, plane_size * plane_size, depth_samples, 3)


def tokens_to_grid(tokens: Tensor, grid: tuple) -> Tensor:
    """(B, L, C) tokens whose last h·w are a row-major patch grid -> (B, C, h, w)."""
    h, w = grid
    if tokens.shape[1] < h * w:
        raise ValueError(f"lift: {tokens.shape[1]} image tokens cannot hold a {h}x{w} patch grid")
    return tokens[:, -h * w:].transpose(1, 2).reshape(tokens.shape[0], tokens.shape[-1], h, w)


class PixelFeatures(nn.Module):
    """A shallow convolutional feature map of the input image at its own resolution, for lifting
    silhouette detail finer than a patch: images (B,H,W,3) or (B,3,H,W) in [0,1] -> (B, C, H, W)."""

    def __init__(self, channels: int = 16):
        super().__init__()
        self.channels = int(channels)
        self.net = nn.Sequential(nn.Conv2d(3, channels, 3, padding=1), nn.SiLU(),
                                 nn.Conv2d(channels, channels, 3, padding=1))

    def forward(self, images: Tensor) -> Tensor:
        from .encoders import to_channels_first

        return self.net(to_channels_first(images).float() * 2 - 1)


class PixelUNet(nn.Module):
    """A small U-Net over the input image (ours, not in the paper): (B,H,W,3) or (B,3,H,W) in
    [0,1] -> (B, C, H, W) features at the image's resolution whose receptive field spans the whole
    preprocessed input (three stride-2 levels, and the mean of the coarsest level added back to each
    of its cells), so a pixel's feature can say which part of the body it shows and how the body is
    posed, not only whether it is foreground (:class:`PixelFeatures` sees 5×5 pixels). ``width``:
    channels of the first level (doubled per level, capped at 4×)."""

    def __init__(self, channels: int = 16, width: int = 16, levels: int = 3):
        super().__init__()
        self.channels = int(channels)
        widths = [int(width) * min(2 ** i, 4) for i in range(int(levels) + 1)]
        self.stem = nn.Sequential(nn.Conv2d(3, widths[0], 3, padding=1), nn.SiLU())
        self.down = nn.ModuleList(nn.Sequential(nn.Conv2d(widths[i], widths[i + 1], 3, stride=2, padding=1), nn.SiLU(),
                                                nn.Conv2d(widths[i + 1], widths[i + 1], 3, padding=1), nn.SiLU())
                                  for i in range(int(levels)))
        self.context = nn.Linear(widths[-1], widths[-1])
        self.up = nn.ModuleList(nn.Sequential(nn.Conv2d(widths[i + 1] + widths[i], widths[i], 3, padding=1), nn.SiLU())
                                for i in reversed(range(int(levels))))
        self.head = nn.Conv2d(widths[0], self.channels, 1)

    def forward(self, images: Tensor) -> Tensor:
        from .encoders import to_channels_first

        x = self.stem(to_channels_first(images).float() * 2 - 1)
        skips = [x]
        for down in self.down:
            x = down(x)
            skips.append(x)
        skips.pop()
        x = x + self.context(x.mean((-2, -1)))[..., None, None]  # the whole image, at every cell
        for up in self.up:
            skip = skips.pop()
            x = F.interpolate(x, size=skip.shape[-2:], mode="bilinear", align_corners=False)
            x = up(torch.cat([x, skip], 1))
        return self.head(x)


#: pixel feature encoders of the pixel lifts (``model.pixel_encoder``)
PIXEL_ENCODERS = {"shallow": PixelFeatures, "unet": PixelUNet}


class ProjectiveLift(nn.Module):
    """An image feature map -> per-cell plane features (B, 3·P², channels), back-projected.

    Each plane cell averages the features found at the projections of D points along the plane's
    normal through the cube (bilinear lookup in the feature map, which spans the whole input
    image; points that project outside it take the border feature), then a per-plane linear map.

    Args:
        context_dim: width of the feature map; channels: output width; plane_size: P;
        radius: half-size of the triplane cube (the field's radius); depth_samples: D.

    forward(feat (B, C, h, w), K (B,3,3) intrinsics of the preprocessed input image of size
    image_hw = (H, W), R (B,3,3), t (B,3) the input camera's pose in the model frame).
    """

    def __init__(self, context_dim: int, channels: int, plane_size: int, radius: float, depth_samples: int = 8):
        super().__init__()
        self.plane_size, self.radius, self.depth_samples = int(plane_size), float(radius), int(depth_samples)
        self.norm = nn.LayerNorm(context_dim)
        self.proj = nn.ModuleList(nn.Linear(context_dim, channels) for _ in range(3))

    def forward(self, feat: Tensor, K: Tensor, R: Tensor, t: Tensor, image_hw: tuple) -> Tensor:
        b = feat.shape[0]
        x = self.norm(feat.permute(0, 2, 3, 1))  # (B, h, w, C)
        p, d = self.plane_size, self.depth_samples
        pts = plane_points(p, self.radius, d, x.device).expand(b, -1, -1, -1, -1)  # (B, 3, P², D, 3)
        out = []
        for k, proj in enumerate(self.proj):
            # the linear map commutes with the bilinear lookup and the mean (weights sum to 1):
            # project first, then look up the narrower features
            looked = lookup_points(proj(x).permute(0, 3, 1, 2), pts[:, k].reshape(b, -1, 3), K, R, t, image_hw)
            out.append(looked.view(b, p * p, d, -1).mean(2))  # (B, P², C)
        return torch.cat(out, 1)


def lookup_points(feat: Tensor, points: Tensor, K: Tensor, R: Tensor, t: Tensor, image_hw: tuple) -> Tensor:
    """feat (B,C,h,w) spanning the input image of size image_hw; points (B,N,3) in the model frame
    -> (B,N,C) features at their projections (bilinear; outside the image: the border feature)."""
    b = feat.shape[0]
    uv = project_points(points, K.to(feat).expand(b, 3, 3), R.to(feat).expand(b, 3, 3), t.to(feat).expand(b, 3))
    H, W = image_hw
    g = torch.stack([uv[..., 0] / W * 2 - 1, uv[..., 1] / H * 2 - 1], -1)
    out = F.grid_sample(feat, g[:, None].to(feat), mode="bilinear", padding_mode="border", align_corners=False)
    return out[:, :, 0].transpose(1, 2)


class PixelAlignedField(nn.Module):
    """A field bound to one batch of input images: every queried point also gets the pixel features
    at its projection into its input image and its own position (PixelNeRF-style conditioning; not
    in the paper). The wrapped field needs ``point_channels`` = feature channels + 3.

    Built per render by :class:`moremouse.models.reconstructor.MoReMouseNet`; called like the
    wrapped field (``forward(triplanes, points, heads)``)."""

    def __init__(self, field: nn.Module, feat: Tensor, K: Tensor, R: Tensor, t: Tensor, image_hw: tuple):
        super().__init__()
        self.field, self.feat, self.cam, self.image_hw = field, feat, (K, R, t), image_hw

    def forward(self, triplanes: Tensor, points: Tensor, heads=None):
        pf = lookup_points(self.feat, points, *self.cam, self.image_hw)
        # the point's own position (in cube units) beside its pixel features: the pixel features
        # alone are the same along a ray, so where on the body a point lies (the geodesic
        # embedding) must come from the triplanes or the position
        pf = torch.cat([pf, points.to(pf) / float(self.field.radius)], -1)
        return self.field(triplanes, points, heads=heads, point_features=pf)


__all__ = ["ProjectiveLift", "PixelAlignedField", "lookup_points", "PixelFeatures", "LIFTS", "project_points", "plane_points", "plane_token_centres",
           "tokens_to_grid"]
