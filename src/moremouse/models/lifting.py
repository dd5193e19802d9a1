"""Projective lifting of image patch features onto the triplane query tokens (not in the paper).

Every triplane cell is a line through the cube along its plane's normal; projected through the
input camera (preprocessed intrinsics A·K, so the preprocessing zoom is undone exactly, and the
camera's pose in the model frame: rotation I in the ``input_view`` frame, the input camera's own
rotation in the ``world`` frame) that line covers known image patches. The lift averages the patch
features found along it and adds a linear map of them to the cell's learned query token (and,
with ``project_skip``, to the output triplane). The transformer still cross-attends to every
token; the lift only removes the need to learn where to look.

Why (measured, see README): the tiny LRM trained from random init on the CPU learned one mean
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
#: from a shallow convolutional map of the input pixels instead of the patch tokens
#: ``pixel_aligned``: as ``project``, and every field query also gets the pixel features at its
#: projection into the input image (PixelNeRF-style)
LIFTS = ("none", "project", "project_skip", "project_pixels", "pixel_aligned")


def plane_token_centres(plane_size: int, radius: float, device=None) -> Tensor:
    """(P,) centres of P cells spanning [-radius, radius] (grid_sample, align_corners=False)."""
    i = torch.arange(plane_size, dtype=torch.float32, device=device)
    return (2.0 * (i + 0.5) / plane_size - 1.0) * radius


def project_points(points: Tensor, K: Tensor, R: Tensor, t: Tensor) -> Tensor:
    """Pixels of model-frame points.

    Args:
        points: (B, N, 3); K: (B, 3, 3) pixel intrinsics; R: (B, 3, 3), t: (B, 3) the camera's
            pose in the model frame (X_cam = R X + t).
    Returns:
        (B, N, 2) continuous pixel coordinates (u, v) (pixel i spans [i, i+1]).
    """
    X = torch.einsum("bij,bnj->bni", R, points) + t[:, None, :]
    z = X[..., 2:3].clamp_min(1e-4)
    uv1 = torch.einsum("bij,bnj->bni", K, torch.cat([X[..., :2] / z, torch.ones_like(z)], -1))
    return uv1[..., :2]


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
        b, h, w = feat.shape[0], feat.shape[-2], feat.shape[-1]
        x = self.norm(feat.permute(0, 2, 3, 1))  # (B, h, w, C)
        K, R, t = K.to(x).expand(b, 3, 3), R.to(x).expand(b, 3, 3), t.to(x).expand(b, 3)
        p, d = self.plane_size, self.depth_samples
        pts = plane_points(p, self.radius, d, x.device)  # (3, P², D, 3)
        H, W = image_hw
        out = []
        for k, proj in enumerate(self.proj):
            # the linear map commutes with the bilinear lookup and the mean (weights sum to 1):
            # project first, then look up the narrower features
            fk = proj(x).permute(0, 3, 1, 2)
            uv = project_points(pts[k].reshape(1, -1, 3).expand(b, -1, -1), K, R, t)
            g = torch.stack([uv[..., 0] / W * 2 - 1, uv[..., 1] / H * 2 - 1], -1)  # grid_sample coords
            looked = F.grid_sample(fk, g[:, None], mode="bilinear", padding_mode="border", align_corners=False)
            out.append(looked[:, :, 0].view(b, -1, p * p, d).mean(3).transpose(1, 2))  # (B, P², C)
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

    Built per render by :class:`moremouse.models.reconstructor.MoReMouseNet`; behaves like the
    wrapped field (``forward(triplanes, points, heads)``)."""

    def __init__(self, field: nn.Module, feat: Tensor, K: Tensor, R: Tensor, t: Tensor, image_hw: tuple):
        super().__init__()
        self.field, self.feat, self.cam, self.image_hw = field, feat, (K, R, t), image_hw

    def __getattr__(self, name: str):
        try:
            return super().__getattr__(name)
        except AttributeError:
            return getattr(self.field, name)

    def forward(self, triplanes: Tensor, points: Tensor, heads=None):
        pf = lookup_points(self.feat, points, *self.cam, self.image_hw)
        # the point's own position (in cube units) beside its pixel features: the pixel features
        # alone are the same along a ray, so where on the body a point lies (the geodesic
        # embedding) must come from the triplanes or the position
        pf = torch.cat([pf, points.to(pf) / float(self.field.radius)], -1)
        return self.field(triplanes, points, heads=heads, point_features=pf)


__all__ = ["ProjectiveLift", "PixelAlignedField", "lookup_points", "PixelFeatures", "LIFTS", "project_points", "plane_points", "plane_token_centres",
           "tokens_to_grid"]
