"""A ring of cameras around the origin (e.g. a cylinder arena filmed from the side)."""

from __future__ import annotations

import math

import torch


def ring_rig(num_views: int = 8, radius: float = 2.22, elevation_deg: float = 15.0, fov_deg: float = 29.86,
             resolution: int = 256):
    """N cameras on a horizontal ring at one elevation, looking at the origin."""
    from moremouse.cameras import Cameras, look_at
    from moremouse.cameras.rigs import intrinsics_from_fov

    if num_views < 1:
        raise ValueError("ring rig needs num_views >= 1")
    az = torch.arange(num_views, dtype=torch.float32) * (2 * math.pi / num_views)
    el = math.radians(elevation_deg)
    centers = radius * torch.stack([math.cos(el) * torch.cos(az), math.cos(el) * torch.sin(az),
                                    torch.full_like(az, math.sin(el))], -1)
    R, t = look_at(centers)
    K = intrinsics_from_fov(fov_deg, resolution, resolution, num_views)
    return Cameras(K, R, t, resolution, resolution, None, [f"ring{i}" for i in range(num_views)],
                   near=max(radius - 1.5, 1e-3), far=radius + 1.5)
