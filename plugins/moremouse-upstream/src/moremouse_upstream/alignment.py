"""Placing an upstream method's reconstruction into the moremouse scene frame.

Every upstream method reconstructs its input image in its own frame, under its own input camera
(:class:`UpstreamView`: pose, field of view and input size, read off its code). moremouse gives
the input camera in the scene frame (``input_camera``: pose and the intrinsics of the
preprocessed image) and the paper's normalisation (object centred at the scene origin, fixed
FoV). The placement (LRM convention: the reconstruction is expressed relative to the input view)
is the similarity ``X_scene = s · R · X_up + t`` with

* ``R_in^T · R_up``: the upstream input camera's axes become the scene input camera's axes;
* depth normalisation: the upstream origin sits at depth ``d_up`` in front of its input camera,
  the scene origin at depth ``z0 = t_in[2]`` in front of ours; a pinhole image fixes an object
  only up to a common scale of size and depth, so the reconstruction is scaled by
  ``σ = z0 / d_up`` (exact: scaling every camera-frame point keeps every projection);
* image mapping: the upstream image is our preprocessed image mapped by the pixel similarity
  ``B`` (resize / re-centring / re-scaling to the method's foreground fraction), so in our pixels
  the upstream camera is ``K_eq = B^-1 · K_up``. The upstream origin appears at our pixel
  ``p0 = K_eq · t_up / d_up``, on our ray ``q0 = z0 · K_in^-1 · p0``. Where that ray is off our
  optical axis (our centring moved the principal point), the upstream camera is turned about its
  centre onto the ray (``turn``: the smallest rotation taking +z to ``q0``; a camera rotation changes
  the image by a homography, close to the shift in ``B``) and the depth normalisation uses the
  distance along the ray, ``σ = |q0| / d_up``. Where the focal lengths differ, the object is scaled
  by ``k = f_eq / f_in`` about its centre: exact at the centre, first order around it; a method whose
  FoV differs from the photo's sees another perspective than the photo's, which no similarity
  undoes (README of the plug-in: measured error).

``X_scene = s · R · X_up + t`` with ``s = k · |q0| / d_up``, ``R = R_in^T · turn · R_up`` and
``t = R_in^T (q0 - t_in)``. When ``K_eq = K_in`` the placement is exact for every point
(``turn = I``, ``s = σ``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Dict, Sequence

import torch
from torch import Tensor

from moremouse.cameras import Cameras, look_at
from moremouse.cameras.rigs import intrinsics_from_fov
from moremouse.geometry.rotations import matrix_to_quat, quat_mul


@dataclass(frozen=True)
class UpstreamView:
    """An upstream method's input camera in its own frame (OpenCV axes: x right, y down, z forward).

    Attributes:
        R: (3,3) world-to-camera rotation in the upstream frame; t: (3,) translation.
        fov_deg: full field of view across the (square) input image, degrees.
        size: side of the upstream input image in pixels.
    """

    R: Tensor
    t: Tensor
    fov_deg: float
    size: int

    @property
    def K(self) -> Tensor:
        """(3,3) pixel intrinsics at ``size`` × ``size``, principal point at the image centre."""
        return intrinsics_from_fov(self.fov_deg, self.size, self.size, 1, dtype=self.R.dtype)[0]

    def cameras(self) -> Cameras:
        """The view as a 1-camera :class:`Cameras` (near/far around the upstream origin)."""
        d = float(self.t[2])
        return Cameras(self.K[None], self.R[None], self.t[None], self.size, self.size, None, ["upstream_input"],
                       near=max(d * 0.05, 1e-3), far=d * 3.0)


def look_at_view(center: Sequence[float], up: Sequence[float], fov_deg: float, size: int) -> UpstreamView:
    """An upstream input camera at ``center`` (3,) looking at the upstream origin with world ``up``."""
    c = torch.tensor([list(center)], dtype=torch.float32)
    R, t = look_at(c, up=tuple(float(u) for u in up))
    return UpstreamView(R[0], t[0], float(fov_deg), int(size))


def view_from_w2c(w2c: Tensor, fov_deg: float, size: int, opengl: bool = True) -> UpstreamView:
    """An :class:`UpstreamView` from a (4,4) world-to-camera matrix; ``opengl``: camera axes x right,
    y up, z backward (flipped to OpenCV here)."""
    m = w2c.detach().to(torch.float32).cpu()
    R, t = m[:3, :3].clone(), m[:3, 3].clone()
    if opengl:
        flip = torch.diag(torch.tensor([1.0, -1.0, -1.0]))
        R, t = flip @ R, flip @ t
    return UpstreamView(R, t, float(fov_deg), int(size))


@dataclass(frozen=True)
class Placement:
    """The similarity ``X_scene = scale · R · X_up + t`` (R (3,3), t (3,))."""

    scale: float
    R: Tensor
    t: Tensor

    def points(self, X: Tensor) -> Tensor:
        """(N,3) upstream-frame points -> (N,3) scene-frame points."""
        return self.scale * X @ self.R.to(X).T + self.t.to(X)

    def inverse_points(self, X: Tensor) -> Tensor:
        """(N,3) scene-frame points -> (N,3) upstream-frame points."""
        return (X - self.t.to(X)) @ self.R.to(X) / self.scale

    def gaussians(self, means: Tensor, quats: Tensor, scales: Tensor) -> Dict[str, Tensor]:
        """Upstream Gaussians (means (N,3), quats (N,4) wxyz, scales (N,3)) in the scene frame."""
        q = matrix_to_quat(self.R.to(means)).expand_as(quats)
        return {"means": self.points(means), "quats": quat_mul(q, quats), "scales": scales * self.scale}

    def cameras_to_upstream(self, cameras: Cameras) -> Cameras:
        """Scene-frame cameras as the same cameras in the upstream frame (to render an upstream
        field, e.g. TripoSR's NeRF, in them): ``R' = R · R_p``, ``t' = (R · t_p + t) / s``; depths
        (near/far) scale by ``1 / s``; images stay the same."""
        Rp, tp = self.R.to(cameras.R), self.t.to(cameras.R)
        R = cameras.R @ Rp
        t = (torch.einsum("nij,j->ni", cameras.R, tp) + cameras.t) / self.scale
        return Cameras(cameras.K, R, t, cameras.width, cameras.height, cameras.dist, list(cameras.names),
                       cameras.near / self.scale, cameras.far / self.scale)


def _turn_z_to(d: Tensor) -> Tensor:
    """(3,3) smallest rotation taking +z to the unit vector ``d`` (3,) (Rodrigues)."""
    z = torch.tensor([0.0, 0.0, 1.0], dtype=d.dtype)
    axis, c = torch.linalg.cross(z, d), float(d @ z)
    s = float(axis.norm())
    if s < 1e-12:
        return torch.eye(3, dtype=d.dtype)
    a = axis / s
    K = torch.tensor([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]], dtype=d.dtype)
    return torch.eye(3, dtype=d.dtype) + s * K + (1 - c) * K @ K


def place(view: UpstreamView, B: Tensor, input_camera: Cameras, off_axis: bool = True) -> Placement:
    """The placement of a reconstruction made under ``view`` from our preprocessed input image.

    Args:
        view: the upstream method's input camera in its frame.
        B: (3,3) pixel similarity from our preprocessed input image to the upstream input image
            (``preprocess_input``'s ``A`` when re-fitting the image for the method).
        input_camera: 1 camera: our input view in the scene frame (K of the preprocessed image).
        off_axis: where the upstream origin appears off our optical axis, turn the upstream camera
            (about its centre) onto the ray through it, and normalise by the distance along that ray
            (a camera rotation changes the image by a homography, close to the shift ``B`` applies);
            False: keep the optical axes parallel and normalise by depth (weak perspective).
    """
    dt = torch.float64
    K_in, R_in, t_in = input_camera.K[0].to(dt), input_camera.R[0].to(dt), input_camera.t[0].to(dt)
    R_u, t_u, K_u = view.R.to(dt), view.t.to(dt), view.K.to(dt)
    d_u, z0 = float(t_u[2]), float(t_in[2])
    if d_u <= 0 or z0 <= 0:
        raise ValueError(f"upstream origin depth {d_u:.3g} and scene origin depth {z0:.3g} must both be in front "
                         "of their input cameras (> 0)")
    K_eq = torch.linalg.inv(B.to(dt)) @ K_u
    p0 = K_eq @ (t_u / d_u)  # upstream origin's pixel in our preprocessed image (homogeneous, w = 1)
    q0 = z0 * torch.linalg.inv(K_in) @ p0  # its ray in our camera frame, at the scene origin's depth
    k = float(torch.sqrt(K_eq[0, 0] * K_eq[1, 1]) / torch.sqrt(K_in[0, 0] * K_in[1, 1]))
    turn = _turn_z_to(q0 / q0.norm()) if off_axis else torch.eye(3, dtype=dt)
    scale = k * float(q0.norm() if off_axis else z0) / d_u
    R = R_in.T @ turn @ R_u
    t = R_in.T @ (q0 - t_in)
    return Placement(scale, R.float(), t.float())


__all__ = ["UpstreamView", "Placement", "look_at_view", "view_from_w2c", "place"]
