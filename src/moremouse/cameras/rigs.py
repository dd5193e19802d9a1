"""Synthetic camera rigs: the paper's dense-view sphere, the 4 orthogonal evaluation views, and a
built-in 6-camera rig shaped like the DANNCE ``markerless_mouse_1`` arena."""

from __future__ import annotations

import math
from typing import Optional, Sequence

import torch
from torch import Tensor

from ..registry import register
from .camera import Cameras

#: Dense-view dataset geometry (paper appendix).
PAPER_RADIUS = 2.22
PAPER_FOV_DEG = 29.86
PAPER_MM_TO_UNIT = 1.0 / 180.0


def look_at(centers: Tensor, target: Optional[Tensor] = None, up: Sequence[float] = (0.0, 0.0, 1.0)) -> tuple:
    """World-to-camera (R, t) for cameras at ``centers`` (N,3) whose optical axes pass through ``target``.

    OpenCV axes: z forward, y down (so world ``up`` appears up in the image). Views parallel to
    ``up`` (top-down / bottom-up) use world +y as the image "up" instead.
    """
    target = torch.zeros(3, dtype=centers.dtype, device=centers.device) if target is None else target
    z = target - centers
    z = z / z.norm(dim=-1, keepdim=True)
    upv = torch.as_tensor(up, dtype=centers.dtype, device=centers.device).expand_as(z)
    alt = torch.tensor([0.0, -1.0, 0.0], dtype=centers.dtype, device=centers.device).expand_as(z)
    parallel = torch.cross(z, upv, dim=-1).norm(dim=-1, keepdim=True) < 1e-6
    upv = torch.where(parallel, alt, upv)
    x = torch.cross(z, upv, dim=-1)
    x = x / x.norm(dim=-1, keepdim=True)
    y = torch.cross(z, x, dim=-1)
    R = torch.stack([x, y, z], dim=1)  # rows = camera axes in world
    t = -torch.einsum("nij,nj->ni", R, centers)
    return R, t


def intrinsics_from_fov(fov_deg: float, width: int, height: int, n: int, dtype=torch.float32) -> Tensor:
    """(n,3,3) pinhole K with the given full field of view across the image width (square pixels)."""
    f = 0.5 * width / math.tan(math.radians(fov_deg) / 2)
    K = torch.tensor([[f, 0, width / 2], [0, f, height / 2], [0, 0, 1]], dtype=dtype)
    return K.expand(n, 3, 3).clone()


def fibonacci_sphere(n: int, include_poles: bool = True, dtype=torch.float32) -> Tensor:
    """(n,3) near-uniform unit vectors; with ``include_poles`` the first two are exactly +z / -z."""
    if n < 1:
        raise ValueError("need at least one view")
    if include_poles and n >= 2:
        rest = fibonacci_sphere(n - 2, include_poles=False, dtype=dtype) if n > 2 else torch.zeros(0, 3, dtype=dtype)
        poles = torch.tensor([[0.0, 0.0, 1.0], [0.0, 0.0, -1.0]], dtype=dtype)
        return torch.cat([poles, rest])
    i = torch.arange(n, dtype=torch.float64) + 0.5
    zc = 1 - 2 * i / n
    r = torch.sqrt((1 - zc * zc).clamp_min(0))
    phi = i * math.pi * (3 - math.sqrt(5))
    return torch.stack([r * torch.cos(phi), r * torch.sin(phi), zc], -1).to(dtype)


def random_rotation(generator: torch.Generator, dtype=torch.float32) -> Tensor:
    """Uniform random rotation matrix (3,3) about the z axis only, so poles stay poles."""
    a = torch.rand((), generator=generator, dtype=torch.float64) * 2 * math.pi
    c, s = math.cos(a), math.sin(a)
    return torch.tensor([[c, -s, 0], [s, c, 0], [0, 0, 1]], dtype=dtype)


@register("rig", "sphere")
def sphere_rig(num_views: int = 64, radius: float = PAPER_RADIUS, fov_deg: float = PAPER_FOV_DEG,
               resolution: int = 800, include_poles: bool = True, seed: Optional[int] = None,
               jitter: float = 0.0) -> Cameras:
    """Dense-view rig: ``num_views`` cameras on a sphere looking at the origin.

    Views are a Fibonacci lattice (top-down and bottom-up included); ``seed`` spins the lattice
    about z and ``jitter`` (radians) perturbs each direction so that two seeds give two
    independent view sets of one frame.
    """
    dirs = fibonacci_sphere(num_views, include_poles)
    if seed is not None:
        g = torch.Generator().manual_seed(int(seed))
        dirs = dirs @ random_rotation(g).T
        if jitter > 0:
            dirs = dirs + jitter * torch.randn(dirs.shape, generator=g)
            dirs = dirs / dirs.norm(dim=-1, keepdim=True)
    centers = radius * dirs
    R, t = look_at(centers)
    K = intrinsics_from_fov(fov_deg, resolution, resolution, num_views)
    names = [f"view{i:03d}" for i in range(num_views)]
    return Cameras(K, R, t, resolution, resolution, None, names, near=max(radius - 1.5, 1e-3), far=radius + 1.5)


#: The 4 orthogonal evaluation views. The mouse faces -y and its left side is +x (MAMMAL frame).
EVAL_VIEW_DIRECTIONS = {
    "front": (0.0, -1.0, 0.0),
    "back": (0.0, 1.0, 0.0),
    "left": (1.0, 0.0, 0.0),
    "right": (-1.0, 0.0, 0.0),
}


@register("rig", "eval4")
def orthogonal_eval_rig(radius: float = PAPER_RADIUS, fov_deg: float = PAPER_FOV_DEG, resolution: int = 800,
                        views: Sequence[str] = ("front", "back", "left", "right")) -> Cameras:
    """Front / back / left / right cameras on the equator, 90° apart in azimuth."""
    centers = radius * torch.tensor([EVAL_VIEW_DIRECTIONS[v] for v in views])
    R, t = look_at(centers)
    K = intrinsics_from_fov(fov_deg, resolution, resolution, len(views))
    return Cameras(K, R, t, resolution, resolution, None, list(views), near=max(radius - 1.5, 1e-3), far=radius + 1.5)


@register("rig", "dannce_like")
def dannce_like_rig(width: int = 1152, height: int = 1024, focal: float = 1660.0,
                    distance_mm: float = 330.0, num_cameras: int = 6,
                    elevations_deg: Sequence[float] = (20.0, 35.0, 25.0, 40.0, 22.0, 30.0),
                    target_mm: Sequence[float] = (0.0, 0.0, 30.0)) -> Cameras:
    """A built-in stand-in for the markerless_mouse_1 rig: cameras evenly spaced in azimuth
    around an open-field arena (world in mm, z up, floor at z = 0), slightly above the floor,
    all aimed at a point above the arena centre. Focal length and image size are those of the
    DANNCE cameras (about 1660 px, 1152x1024), no distortion."""
    az = torch.arange(num_cameras, dtype=torch.float64) * (2 * math.pi / num_cameras) + math.radians(15)
    el = torch.tensor([math.radians(elevations_deg[i % len(elevations_deg)]) for i in range(num_cameras)],
                      dtype=torch.float64)
    target = torch.tensor(target_mm, dtype=torch.float64)
    dirs = torch.stack([torch.cos(el) * torch.cos(az), torch.cos(el) * torch.sin(az), torch.sin(el)], -1)
    centers = target + distance_mm * dirs
    R, t = look_at(centers, target)
    K = torch.tensor([[focal, 0, width / 2], [0, focal, height / 2], [0, 0, 1]], dtype=torch.float64)
    K = K.expand(num_cameras, 3, 3)
    names = [f"Camera{i + 1}" for i in range(num_cameras)]
    return Cameras(K.float(), R.float(), t.float(), width, height, None, names, near=10.0, far=5000.0)
