"""EWA projection of 3D Gaussians to image-space means, conics, depths and radii (pinhole, OpenCV).

Conventions (as in 3D Gaussian Splatting / gsplat):
    quats are (w, x, y, z); they are normalised here, so any non-zero quaternion is accepted.
    Σ = R S Sᵀ Rᵀ with S = diag(scales).
    Pixel centres are at integer + 0.5; conics are the upper triangle (a, b, c) of Σ2d⁻¹, so a
    Gaussian's weight at offset d is exp(-(½ a dx² + ½ c dy² + b dx dy)).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

from ...geometry.rotations import quat_to_matrix

#: Low-pass filter added to the 2D covariance diagonal (pixels²): every splat covers ~1 pixel.
EPS2D = 0.3
#: Splat extent in standard deviations along the major axis.
SIGMA_EXTENT = 3.0


@dataclass
class Projected:
    """Per-camera projected Gaussians (B cameras, N Gaussians).

    means2d: (B,N,2) pixel coordinates; conics: (B,N,3) (a, b, c) of Σ2d⁻¹; depths: (B,N) camera z;
    radii: (B,N) integer pixel radius, 0 = culled (not differentiable); cov2d: (B,N,2,2) dilated;
    compensation: (B,N) sqrt(det Σ2d / det(Σ2d + eps2d·I)), the opacity factor of gsplat's
    "antialiased" mode (Mip-Splatting's 2D filter: dilation keeps each splat's total weight).
    """

    means2d: Tensor
    conics: Tensor
    depths: Tensor
    radii: Tensor
    cov2d: Tensor
    compensation: Tensor

    @property
    def visible(self) -> Tensor:
        """(B,N) bool: survives culling."""
        return self.radii > 0


def covariance_3d(quats: Tensor, scales: Tensor) -> Tensor:
    """Σ = R S Sᵀ Rᵀ. quats (N,4) wxyz, scales (N,3) -> (N,3,3)."""
    M = quat_to_matrix(quats) * scales[..., None, :]
    return M @ M.transpose(-1, -2)


def project_gaussians(means: Tensor, covars: Tensor, viewmats: Tensor, Ks: Tensor, width: int, height: int,
                      near: float = 0.01, far: float = 1e10, eps2d: float = EPS2D) -> Projected:
    """EWA splatting (Zwicker et al.) with the 3DGS frustum-clamped Jacobian.

    Args:
        means: (N,3) world means. covars: (N,3,3) world covariances.
        viewmats: (B,4,4) world-to-camera. Ks: (B,3,3) intrinsics (skew in K[0,1] honoured for the mean).
    Returns:
        :class:`Projected`. Culled Gaussians (behind ``near``, beyond ``far``, degenerate, or whose
        3σ disc misses the image) get radius 0 and finite, gradient-safe values.
    """
    Rv, tv = viewmats[:, :3, :3], viewmats[:, :3, 3]
    mc = torch.einsum("bij,nj->bni", Rv, means) + tv[:, None]  # (B,N,3)
    cc = torch.einsum("bij,njk,blk->bnil", Rv, covars, Rv)  # (B,N,3,3)
    z = mc[..., 2]
    in_depth = (z > near) & (z < far)
    # Culled points get z = 1 so that no inf/NaN enters the graph (their gradient is masked anyway).
    zs = torch.where(in_depth, z, torch.ones_like(z))
    fx, fy = Ks[:, 0, 0, None], Ks[:, 1, 1, None]
    cx, cy = Ks[:, 0, 2, None], Ks[:, 1, 2, None]
    # Clamp the point used for the Jacobian to 1.3x the frustum (3DGS): far off-screen splats
    # would otherwise get huge, meaningless footprints.
    lim_xp, lim_xn = (width - cx) / fx + 0.15 * width / fx, cx / fx + 0.15 * width / fx
    lim_yp, lim_yn = (height - cy) / fy + 0.15 * height / fy, cy / fy + 0.15 * height / fy
    tx = zs * torch.minimum(torch.maximum(mc[..., 0] / zs, -lim_xn), lim_xp)
    ty = zs * torch.minimum(torch.maximum(mc[..., 1] / zs, -lim_yn), lim_yp)
    O = torch.zeros_like(zs)
    J = torch.stack([fx / zs, O, -fx * tx / zs ** 2, O, fy / zs, -fy * ty / zs ** 2], -1).reshape(zs.shape + (2, 3))
    cov_raw = J @ cc @ J.transpose(-1, -2)
    cov2d = cov_raw + eps2d * torch.eye(2, dtype=means.dtype, device=means.device)
    a, b, c = cov2d[..., 0, 0], 0.5 * (cov2d[..., 0, 1] + cov2d[..., 1, 0]), cov2d[..., 1, 1]
    det = a * c - b * b
    det_raw = cov_raw[..., 0, 0] * cov_raw[..., 1, 1] - 0.25 * (cov_raw[..., 0, 1] + cov_raw[..., 1, 0]) ** 2
    ok = in_depth & (det > 0)
    det_s = torch.where(ok, det, torch.ones_like(det))
    conics = torch.stack([c / det_s, -b / det_s, a / det_s], -1)
    uv = torch.einsum("bij,bnj->bni", Ks[:, :2, :3], mc) / zs[..., None]
    with torch.no_grad():
        mid = 0.5 * (a + c)
        lam_max = mid + torch.sqrt((mid * mid - det).clamp_min(0.0))
        radii = torch.ceil(SIGMA_EXTENT * torch.sqrt(lam_max.clamp_min(0.0)))
        inside = ((uv[..., 0] + radii > 0) & (uv[..., 0] - radii < width)
                  & (uv[..., 1] + radii > 0) & (uv[..., 1] - radii < height))
        radii = torch.where(ok & inside & torch.isfinite(radii), radii, torch.zeros_like(radii)).long()
    comp = (det_raw / det_s).clamp(1e-8, 1.0).sqrt() * ok.to(det.dtype)
    return Projected(uv, conics, z, radii, cov2d, comp)
