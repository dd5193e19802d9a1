"""Batched pinhole cameras in the OpenCV convention: x_pix ~ K · distort(R · X + t).

Camera frame: +x right, +y down, +z forward (optical axis). World units are whatever the scene
uses (millimetres for captures, the 1/180-scaled unit sphere for dense-view scenes).
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from typing import Any, List, Optional, Sequence, Tuple, Union

import torch
from torch import Tensor

Index = Union[int, slice, Sequence[int], Tensor]


@dataclass
class Cameras:
    """N cameras sharing one image size.

    Attributes:
        K: (N, 3, 3) intrinsics (skew allowed in K[:, 0, 1]).
        R: (N, 3, 3) world-to-camera rotation.
        t: (N, 3) world-to-camera translation.
        width, height: image size in pixels.
        dist: (N, 5) OpenCV distortion (k1, k2, p1, p2, k3); zeros = none.
        names: one name per camera.
        near, far: clipping range along +z (scene units).
    """

    K: Tensor
    R: Tensor
    t: Tensor
    width: int
    height: int
    dist: Optional[Tensor] = None
    names: List[str] = field(default_factory=list)
    near: float = 0.01
    far: float = 1.0e4

    def __post_init__(self) -> None:
        n = self.K.shape[0]
        if self.K.shape != (n, 3, 3) or self.R.shape != (n, 3, 3) or self.t.shape != (n, 3):
            raise ValueError(
                f"Cameras: expected K (N,3,3), R (N,3,3), t (N,3); got {tuple(self.K.shape)}, "
                f"{tuple(self.R.shape)}, {tuple(self.t.shape)}"
            )
        if self.dist is None:
            self.dist = self.K.new_zeros(n, 5)
        if self.dist.shape != (n, 5):
            raise ValueError(f"Cameras: dist must be (N,5) (k1,k2,p1,p2,k3), got {tuple(self.dist.shape)}")
        if not self.names:
            self.names = [f"cam{i}" for i in range(n)]
        if len(self.names) != n:
            raise ValueError(f"Cameras: {len(self.names)} names for {n} cameras")
        self.width, self.height = int(self.width), int(self.height)

    # -- container ----------------------------------------------------------------------------
    def __len__(self) -> int:
        return self.K.shape[0]

    def __getitem__(self, idx: Index) -> "Cameras":
        if isinstance(idx, int):
            idx = [idx]
        if isinstance(idx, slice):
            sel = list(range(len(self)))[idx]
        elif isinstance(idx, Tensor):
            sel = idx.flatten().tolist()
        else:
            sel = list(idx)
        ii = torch.as_tensor(sel, dtype=torch.long, device=self.K.device)
        return Cameras(self.K[ii], self.R[ii], self.t[ii], self.width, self.height, self.dist[ii],
                       [self.names[i] for i in sel], self.near, self.far)

    @property
    def device(self) -> torch.device:
        return self.K.device

    def to(self, device=None, dtype=None) -> "Cameras":
        def mv(x: Tensor) -> Tensor:
            return x.to(device=device, dtype=dtype if dtype is not None else x.dtype)

        return Cameras(mv(self.K), mv(self.R), mv(self.t), self.width, self.height, mv(self.dist),
                       list(self.names), self.near, self.far)

    @staticmethod
    def cat(cams: Sequence["Cameras"]) -> "Cameras":
        w, h = cams[0].width, cams[0].height
        if any(c.width != w or c.height != h for c in cams):
            raise ValueError("Cameras.cat: all cameras must share one image size")
        return Cameras(torch.cat([c.K for c in cams]), torch.cat([c.R for c in cams]),
                       torch.cat([c.t for c in cams]), w, h, torch.cat([c.dist for c in cams]),
                       sum((list(c.names) for c in cams), []), cams[0].near, cams[0].far)

    # -- geometry -----------------------------------------------------------------------------
    @property
    def viewmats(self) -> Tensor:
        """(N, 4, 4) world-to-camera matrices."""
        n = len(self)
        m = torch.zeros(n, 4, 4, dtype=self.R.dtype, device=self.R.device)
        m[:, :3, :3] = self.R
        m[:, :3, 3] = self.t
        m[:, 3, 3] = 1.0
        return m

    @property
    def centers(self) -> Tensor:
        """(N, 3) camera centres in world coordinates, C = -Rᵀ t."""
        return -torch.einsum("nji,nj->ni", self.R, self.t)

    def rotate_world(self, Q: Tensor) -> "Cameras":
        """The same cameras after the world is rotated about its origin, X' = Q · X (Q (3,3)):
        R' = R · Qᵀ, t' = t, so every image stays the same."""
        Q = Q.to(self.R)
        return Cameras(self.K, self.R @ Q.transpose(-1, -2), self.t, self.width, self.height, self.dist,
                       list(self.names), self.near, self.far)

    @property
    def has_distortion(self) -> bool:
        return bool((self.dist.abs() > 0).any())

    def fov_y(self) -> Tensor:
        """(N,) vertical field of view in degrees."""
        return torch.rad2deg(2 * torch.atan(0.5 * self.height / self.K[:, 1, 1]))

    def world_to_camera(self, X: Tensor) -> Tensor:
        """X (P,3) or (N,P,3) -> (N,P,3) camera-frame points."""
        if X.dim() == 2:
            X = X.unsqueeze(0).expand(len(self), -1, -1)
        return torch.einsum("nij,npj->npi", self.R, X) + self.t[:, None, :]

    def project(self, X: Tensor, distort: bool = True, eps: float = 1e-8) -> Tuple[Tensor, Tensor]:
        """Project world points.

        Args:
            X: (P,3) shared points or (N,P,3) per-camera points.
            distort: apply the lens distortion model.
        Returns:
            uv: (N,P,2) continuous pixel coordinates. Every renderer in moremouse (mesh,
                Gaussians, NeRF via :meth:`pixel_rays`) puts the centre of pixel (row i, col j)
                at (j + 0.5, i + 0.5), as gsplat does; OpenCV calibrations put it at (j, i), a
                half-pixel offset that is below the calibration error of real rigs.
            z: (N,P) depth along the optical axis.
        """
        Xc = self.world_to_camera(X)
        z = Xc[..., 2]
        z_safe = torch.where(z.abs() < eps, torch.full_like(z, eps), z)
        xy = Xc[..., :2] / z_safe.unsqueeze(-1)
        if distort and self.has_distortion:
            xy = distort_normalized(xy, self.dist)
        uv = torch.einsum("nij,npj->npi", self.K[:, :2, :2], xy) + self.K[:, None, :2, 2]
        return uv, z

    def pixel_rays(self, pixels: Optional[Tensor] = None) -> Tuple[Tensor, Tensor]:
        """World-space rays through pixel centres.

        Args:
            pixels: (N,P,2) pixel coordinates; default: every pixel centre (x + 0.5, y + 0.5)
                in row-major order, P = H*W.
        Returns:
            origins (N,P,3) and unit directions (N,P,3).
        """
        n = len(self)
        if pixels is None:
            ys, xs = torch.meshgrid(
                torch.arange(self.height, device=self.device, dtype=self.K.dtype) + 0.5,
                torch.arange(self.width, device=self.device, dtype=self.K.dtype) + 0.5,
                indexing="ij",
            )
            pixels = torch.stack([xs, ys], -1).reshape(1, -1, 2).expand(n, -1, -1)
        Kinv = torch.linalg.inv(self.K)
        homo = torch.cat([pixels, torch.ones_like(pixels[..., :1])], -1)
        xy = torch.einsum("nij,npj->npi", Kinv, homo)[..., :2]
        if self.has_distortion:
            xy = undistort_normalized(xy, self.dist)
        d_cam = torch.cat([xy, torch.ones_like(xy[..., :1])], -1)
        d_world = torch.einsum("nji,npj->npi", self.R, d_cam)
        d_world = d_world / d_world.norm(dim=-1, keepdim=True)
        origins = self.centers[:, None, :].expand_as(d_world)
        return origins, d_world

    def resized(self, width: int, height: int) -> "Cameras":
        """Same cameras for another image size (intrinsics scaled per axis)."""
        sx, sy = width / self.width, height / self.height
        K = self.K.clone()
        K[:, 0, :] *= sx
        K[:, 1, :] *= sy
        return Cameras(K, self.R, self.t, width, height, self.dist, list(self.names), self.near, self.far)

    # -- I/O ----------------------------------------------------------------------------------
    def to_dict(self) -> dict:
        return {
            "convention": "opencv: x_pix = K * distort(R X + t); dist = (k1, k2, p1, p2, k3)",
            "width": self.width,
            "height": self.height,
            "near": self.near,
            "far": self.far,
            "cameras": [
                {"name": self.names[i], "K": self.K[i].tolist(), "R": self.R[i].tolist(),
                 "t": self.t[i].tolist(), "dist": self.dist[i].tolist()}
                for i in range(len(self))
            ],
        }

    @classmethod
    def from_dict(cls, d: dict, dtype: torch.dtype = torch.float32) -> "Cameras":
        try:
            cams = d["cameras"]
            K = torch.tensor([c["K"] for c in cams], dtype=dtype)
            R = torch.tensor([c["R"] for c in cams], dtype=dtype)
            t = torch.tensor([c["t"] for c in cams], dtype=dtype)
            dist = torch.tensor([c.get("dist", [0.0] * 5) for c in cams], dtype=dtype)
            names = [c.get("name", f"cam{i}") for i, c in enumerate(cams)]
            return cls(K, R, t, d["width"], d["height"], dist, names, d.get("near", 0.01), d.get("far", 1.0e4))
        except (KeyError, TypeError, ValueError, AttributeError) as exc:
            raise ValueError(f"malformed camera dict: {type(exc).__name__}: {exc}") from exc

    def save(self, path: str) -> None:
        """Write the moremouse camera JSON atomically."""
        tmp = f"{path}.tmp{os.getpid()}"
        with open(tmp, "w") as f:
            json.dump(self.to_dict(), f, indent=1)
        os.replace(tmp, path)

    @classmethod
    def load(cls, path: str, dtype: torch.dtype = torch.float32) -> "Cameras":
        from ..errors import InputError
        from ..utils.files import read_json

        d = read_json(path, "moremouse camera JSON")
        try:
            cams = cls.from_dict(d, dtype)
        except ValueError as exc:
            raise InputError(f"{path}: {exc}") from exc
        return check_calibration(cams, path)


#: largest deviation of RᵀR from the identity a calibration's rotation may have
ROTATION_TOLERANCE = 1e-3
#: smallest ratio of K's smallest to largest singular value (below it K is singular)
K_CONDITION_LIMIT = 1e-9


def check_calibration(cams: "Cameras", source: Any) -> "Cameras":
    """``cams`` when every camera read from a calibration (``source``: the file) is usable, else one
    :class:`moremouse.errors.InputError` naming the file, the camera and what is wrong: a K, R, t
    or distortion with NaN or inf, focal lengths that are not > 0, a singular K, an R that is not a
    rotation, or an image size below 1 pixel. Every calibration reader calls it, so a bad file is
    refused where it is read, before any work."""
    from ..errors import InputError

    if cams.width < 1 or cams.height < 1:
        raise InputError(f"{source}: image size {cams.width}x{cams.height} (must be at least 1x1 pixels)")
    K, R = cams.K.detach().double().cpu(), cams.R.detach().double().cpu()
    parts = {"K": K, "R": R, "t": cams.t.detach().double().cpu(), "distortion": cams.dist.detach().double().cpu()}
    for i, name in enumerate(cams.names):
        where = f"{source}: camera {name!r}"
        for what, x in parts.items():
            if not bool(torch.isfinite(x[i]).all()):
                raise InputError(f"{where}: {what} is not finite (NaN or inf): {x[i].tolist()}")
        if not (K[i, 0, 0] > 0 and K[i, 1, 1] > 0):
            raise InputError(f"{where}: the focal lengths K[0,0], K[1,1] must be > 0, got "
                             f"{K[i, 0, 0].item():g}, {K[i, 1, 1].item():g}")
        sv = torch.linalg.svdvals(K[i])
        if not sv[-1] > K_CONDITION_LIMIT * sv[0]:
            raise InputError(f"{where}: K is singular (it cannot map pixels back to rays): {K[i].tolist()}")
        err = (R[i].T @ R[i] - torch.eye(3, dtype=R.dtype)).abs().max().item()
        if err > ROTATION_TOLERANCE or torch.linalg.det(R[i]).item() <= 0:
            raise InputError(f"{where}: R is not a rotation (|RᵀR - I| = {err:.3g}, det "
                             f"{torch.linalg.det(R[i]).item():.3g}): {R[i].tolist()}")
    return cams


def distort_normalized(xy: Tensor, dist: Tensor) -> Tensor:
    """OpenCV radial-tangential distortion of normalized coords. xy (N,P,2), dist (N,5)."""
    k1, k2, p1, p2, k3 = [dist[:, i, None] for i in range(5)]
    x, y = xy[..., 0], xy[..., 1]
    r2 = x * x + y * y
    radial = 1 + k1 * r2 + k2 * r2 * r2 + k3 * r2 * r2 * r2
    xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    return torch.stack([xd, yd], -1)


def undistort_normalized(xy_d: Tensor, dist: Tensor, iters: int = 20) -> Tensor:
    """Invert :func:`distort_normalized` by fixed-point iteration (as cv2.undistortPoints)."""
    k1, k2, p1, p2, k3 = [dist[:, i, None] for i in range(5)]
    x, y = xy_d[..., 0].clone(), xy_d[..., 1].clone()
    for _ in range(iters):
        r2 = x * x + y * y
        radial = 1 + k1 * r2 + k2 * r2 * r2 + k3 * r2 * r2 * r2
        dx = 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
        dy = p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
        x = (xy_d[..., 0] - dx) / radial
        y = (xy_d[..., 1] - dy) / radial
    return torch.stack([x, y], -1)
