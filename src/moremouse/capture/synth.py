"""Synthetic multi-view capture: a posed, textured body model seen by a (DANNCE-like) rig."""

from __future__ import annotations

import logging
from typing import Callable, Dict, Optional, Sequence, Union

import numpy as np
import torch
from torch import Tensor

from ..body.base import PoseParams
from ..cameras import Cameras, dannce_like_rig, read_cameras
from .writer import CaptureWriter

log = logging.getLogger(__name__)


def capture_cameras(calibration: Optional[str] = None, image_size: Optional[int] = 256,
                    calibration_size: Optional[Sequence[int]] = None, keep_distortion: bool = True) -> Cameras:
    """The capture rig: ``read_cameras(calibration)`` or the built-in ``dannce_like_rig()``,
    resized so that the longer image side is ``image_size`` px (aspect kept; None = as calibrated).
    With ``keep_distortion`` the lens distortion stays (the mesh renderer distorts vertices);
    otherwise it is dropped. Either way the saved cameras are those the images were rendered with."""
    cams = read_cameras(str(calibration), calibration_size) if calibration else dannce_like_rig()
    if image_size:
        s = int(image_size) / max(cams.width, cams.height)
        cams = cams.resized(max(1, round(cams.width * s)), max(1, round(cams.height * s)))
    if not keep_distortion:
        cams = Cameras(cams.K, cams.R, cams.t, cams.width, cams.height, None, list(cams.names), cams.near, cams.far)
    return cams


def arena_center(cams: Cameras, floor_z: float = 0.0) -> Tensor:
    """(3,) point on the floor below where the optical axes pass closest to each other
    (least squares), i.e. the middle of what the rig looks at."""
    c = cams.centers.double()
    d = cams.R[:, 2, :].double()  # optical axes in world
    d = d / d.norm(dim=-1, keepdim=True)
    P = torch.eye(3, dtype=torch.float64) - d[:, :, None] * d[:, None, :]  # projectors orthogonal to each axis
    p = torch.linalg.solve(P.sum(0), torch.einsum("nij,nj->i", P, c))
    p[2] = floor_z
    return p.float()


def shift_poses(poses: PoseParams, offset: Union[Tensor, Sequence[float]]) -> PoseParams:
    """Ψ with the global translation moved by ``offset`` (3,) mm."""
    off = torch.as_tensor(offset, dtype=poses.translation.dtype).reshape(1, 3)
    return PoseParams(poses.theta, poses.bone_lengths, poses.rotation, poses.translation + off, poses.scale)


def _texture_kwargs(body) -> Dict[str, Tensor]:
    kw = {}
    for name in ("uvs", "uv_faces", "texture"):
        v = getattr(body, name, None)
        if isinstance(v, Tensor) and v.numel() > 0:
            kw[name] = v
    return kw if len(kw) == 3 else {}


@torch.no_grad()
def render_capture(writer: CaptureWriter, body, poses: PoseParams, renderer, background: Sequence[float],
                   frames_per_call: int = 1, save_vertices: bool = False, progress: bool = True,
                   on_frame: Optional[Callable[[int], None]] = None, summary_every: int = 50) -> Dict[str, float]:
    """Render every pending frame of ``writer`` and write it.

    Args:
        poses: Ψ for all ``writer.num_frames`` frames (batch T).
        background: RGB in [0,1] behind the mouse.
        frames_per_call: frames batched into one renderer call (x C cameras each).
        on_frame: called with the frame number after each frame is complete (progress hooks, tests).
    Returns:
        stats: rendered frames, skipped (already complete), empty views (mouse not visible), seconds.
    """
    import time

    from tqdm import tqdm

    cams = writer.cameras
    C = len(cams)
    T = writer.num_frames
    if poses.batch_size != T:
        raise ValueError(f"need {T} poses, got {poses.batch_size}")
    pending = writer.pending()
    faces = body.faces
    tex = _texture_kwargs(body)
    bg = torch.as_tensor(background, dtype=torch.float32).reshape(3)
    k = max(1, int(frames_per_call))
    stats = {"rendered": 0, "skipped": T - len(pending), "empty_views": 0, "views": 0}
    t0 = time.perf_counter()
    bar = tqdm(total=len(pending), desc="capture", unit="frame", disable=not progress)
    for s in range(0, len(pending), k):
        chunk = pending[s:s + k]
        p = PoseParams.cat([poses[f] for f in chunk])
        out = body(p)
        verts = out.vertices  # (k,V,3) mm
        vv = verts.repeat_interleave(C, dim=0)  # (k*C,V,3): camera-major within a frame
        rig = Cameras.cat([cams] * len(chunk))
        r = renderer(vv, faces, rig, background=bg, **tex)
        rgb, alpha = r["rgb"].clamp(0, 1), r["alpha"].clamp(0, 1)
        for j, f in enumerate(chunk):
            sl = slice(j * C, (j + 1) * C)
            params = p[j].to_numpy_dict()
            if out.keypoints.shape[1] > 0:
                params["keypoints"] = out.keypoints[j].cpu().numpy().astype(np.float32)
            if save_vertices:
                params["vertices"] = verts[j].cpu().numpy().astype(np.float32)
            writer.write_frame(f, rgb[sl], alpha[sl], params)
            cover = alpha[sl].flatten(1).gt(0.5).sum(1)
            stats["empty_views"] += int((cover == 0).sum())
            stats["views"] += C
            stats["rendered"] += 1
            if on_frame is not None:
                on_frame(f)
            if stats["rendered"] % summary_every == 0:
                writer.write_summary()
        bar.update(len(chunk))
    bar.close()
    stats["seconds"] = time.perf_counter() - t0
    writer.write_summary()
    if stats["views"] and stats["empty_views"]:
        log.warning("mouse not visible in %d of %d rendered views", stats["empty_views"], stats["views"])
    return stats

