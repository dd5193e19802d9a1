"""Placing a reconstruction made in a canonical (not input-view) frame: silhouette pose search.

Generative methods such as TRELLIS output an object in their own canonical, gravity-aligned
frame (z up) with no input camera: which side faces the input view is not given. The input
camera's pose relative to the object is estimated here (ours, not the paper's: it does not say
how it placed these methods) by aligning the rendered silhouette to the input mask: for every
yaw on a grid (pitch = the input camera's elevation above the scene's xy plane, z up in both
frames) the object is rendered into the input camera, scaled about its centre to the mask's area
and moved so that its silhouette centroid lands on the mask's (three times), rendered again, and the yaw with
the highest IoU wins.
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Callable, Tuple

import torch
from torch import Tensor

from moremouse.cameras import Cameras

from .alignment import Placement, UpstreamView, look_at_view, place

#: silhouette(placement, cameras) -> alpha (V,h,w,1) of the object placed by ``placement``
Silhouette = Callable[[Placement, Cameras], Tensor]


def input_elevation(input_camera: Cameras) -> float:
    """Elevation (radians) of the input camera above the scene's xy plane, seen from the origin."""
    c = input_camera.centers[0].double()
    return math.atan2(float(c[2]), float(c[:2].norm()))


def yaw_view(yaw: float, pitch: float, distance: float, K_in: Tensor, size: int) -> UpstreamView:
    """A canonical-frame camera at ``yaw`` / ``pitch`` (radians; TRELLIS's convention:
    position r · (sin yaw cos pitch, cos yaw cos pitch, sin pitch), z up) with the field of view
    of our input camera ``K_in`` (3,3) at ``size`` px."""
    pos = [distance * math.sin(yaw) * math.cos(pitch), distance * math.cos(yaw) * math.cos(pitch),
           distance * math.sin(pitch)]
    fov = math.degrees(2 * math.atan(0.5 * size / float(K_in[0, 0])))
    return look_at_view(pos, (0.0, 0.0, 1.0), fov, size)


def _moments(alpha: Tensor) -> Tuple[float, Tensor]:
    """(area in pixels, centroid (2,) x, y) of an (h,w) alpha map."""
    h, w = alpha.shape
    ys, xs = torch.meshgrid(torch.arange(h) + 0.5, torch.arange(w) + 0.5, indexing="ij")
    a = float(alpha.sum())
    if a <= 0:
        return 0.0, torch.tensor([w / 2, h / 2])
    return a, torch.stack([(alpha * xs).sum() / a, (alpha * ys).sum() / a])


def _iou(a: Tensor, b: Tensor) -> float:
    a, b = a > 0.5, b > 0.5
    union = (a | b).sum()
    return float((a & b).sum()) / float(union) if union > 0 else 0.0


def _refit(p: Placement, silhouette: Silhouette, cam: Cameras, target: Tensor) -> Placement:
    """``p`` rescaled about its centre to the target mask's area and shifted (at the centre's
    depth) so the silhouette centroid matches the target's."""
    a, c = _moments(silhouette(p, cam)[0, ..., 0])
    a_t, c_t = _moments(target)
    if a <= 0 or a_t <= 0:
        return p
    f = math.sqrt(a_t / a)
    centre_cam = cam.R[0] @ p.t + cam.t[0]
    uv = cam.K[0] @ (centre_cam / centre_cam[2])
    uv_new = torch.tensor([uv[0] + (c_t[0] - c[0]), uv[1] + (c_t[1] - c[1]), 1.0])
    new_cam = float(centre_cam[2]) * torch.linalg.inv(cam.K[0]) @ uv_new
    t = cam.R[0].T @ (new_cam - cam.t[0])
    return replace(p, scale=p.scale * f, t=t.float())


def search_yaw(silhouette: Silhouette, input_mask: Tensor, input_camera: Cameras, distance: float = 2.0,
               steps: int = 24, resolution: int = 64, refits: int = 3) -> Tuple[Placement, float, float]:
    """The best canonical-frame placement by silhouette IoU.

    Args:
        silhouette: renders the placed object's alpha into cameras (see :data:`Silhouette`).
        input_mask: (H,W,1) our preprocessed input mask; input_camera: its camera (1 view).
        distance: the canonical camera distance used to set the initial scale (any positive value:
            the refit rescales to the mask).
        steps: yaws tried, evenly over 360°; resolution: side of the silhouettes compared;
            refits: scale / centroid refits per yaw.
    Returns:
        (placement, yaw in radians, IoU at ``resolution``).
    """
    cam = input_camera.resized(resolution, resolution).to("cpu")
    target = torch.nn.functional.interpolate(input_mask.float().cpu().permute(2, 0, 1)[None],
                                             size=(resolution, resolution), mode="area")[0, 0]
    pitch = input_elevation(input_camera)
    best = (None, 0.0, -1.0)
    for i in range(int(steps)):
        yaw = 2 * math.pi * i / int(steps)
        view = yaw_view(yaw, pitch, distance, cam.K[0], resolution)
        B = view.K @ torch.linalg.inv(cam.K[0])  # upstream image := our image seen with the view's K
        p = place(view, B, cam)
        for _ in range(refits):  # repeated: a first silhouette cut by the image border misjudges the area
            p = _refit(p, silhouette, cam, target)
        score = _iou(silhouette(p, cam)[0, ..., 0], target)
        if score > best[2]:
            best = (p, yaw, score)
    return best


__all__ = ["search_yaw", "yaw_view", "input_elevation", "Silhouette"]
