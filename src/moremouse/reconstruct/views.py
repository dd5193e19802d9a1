"""Novel views of a reconstructed mesh: the sheet of the paper's 4 orthogonal views and a turntable.

``views.png``: one column per evaluation view (front, back, left, right: ``eval4`` on the dense-view
sphere), rows RGB, embedding colours (first 3 channels; the row is absent when E = 0) and world
normals as (n + 1) / 2, each over white. ``turntable.gif`` / ``turntable.mp4``: ``frames`` views on a
circle of the same radius at ``elevation_deg`` around the z axis, starting in front of the animal.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Dict, List, Optional

import numpy as np
import torch
from torch import Tensor

from ..cameras import Cameras
from ..cameras.rigs import PAPER_FOV_DEG, PAPER_RADIUS, intrinsics_from_fov, look_at, orthogonal_eval_rig
from ..errors import ConfigError
from ..utils.images import save_png, tile_grid, to_uint8
from ..utils.paths import atomic_path
from .mesh import Mesh, mesh_tensors

#: views rendered at once (bounds the renderer's memory)
VIEW_CHUNK = 12


@dataclass
class ViewsConfig:
    """``views`` node: sheet tile size, turntable frames / elevation / fps / size."""

    resolution: int = 256
    pad: int = 2
    turntable_frames: int = 36
    turntable_elevation_deg: float = 15.0
    turntable_fps: int = 12
    turntable_resolution: int = 256

    def __post_init__(self) -> None:
        from dataclasses import asdict

        from ..utils.config_checks import check_config

        check_config({"views": asdict(self)}, ["reconstruct"])  # ranges: moremouse.utils.config_checks
        if self.turntable_resolution % 2:
            raise ConfigError(f"views.turntable_resolution must be even (H.264), got {self.turntable_resolution}")


def turntable_cameras(n: int, resolution: int, elevation_deg: float, radius: float = PAPER_RADIUS,
                      fov_deg: float = PAPER_FOV_DEG) -> Cameras:
    """``n`` cameras around z at ``elevation_deg``, the first in front of the animal (-y)."""
    e = math.radians(elevation_deg)
    a = torch.arange(n, dtype=torch.float64) * (2 * math.pi / n) - math.pi / 2
    centres = radius * torch.stack([math.cos(e) * torch.cos(a), math.cos(e) * torch.sin(a),
                                    torch.full_like(a, math.sin(e))], -1).float()
    R, t = look_at(centres)
    K = intrinsics_from_fov(fov_deg, resolution, resolution, n)
    return Cameras(K, R, t, resolution, resolution, None, [f"turn{i:03d}" for i in range(n)],
                   near=max(radius - 1.5, 1e-3), far=radius + 1.5)


def render_mesh(mesh: Mesh, cameras: Cameras, device="cpu") -> Dict[str, Tensor]:
    """rgb, embedding (when E > 0) and normal images (N,H,W,3) over white, in [0,1], on the CPU."""
    from ..render.mesh.renderer import MeshRenderer

    v, f, rgb, emb = mesh_tensors(mesh, device)
    renderer = MeshRenderer(background=(1.0, 1.0, 1.0), soft_silhouette=False)
    parts: Dict[str, List[Tensor]] = {"rgb": [], "embedding": [], "normal": []}
    for s in range(0, len(cameras), VIEW_CHUNK):
        cams = cameras[s:s + VIEW_CHUNK].to(device)
        out = renderer(v, f, cams, vertex_colors=rgb, attributes=None if emb is None else {"embedding": emb[:, :3]})
        a = out["alpha"]
        parts["rgb"].append(out["rgb"].clamp(0, 1).cpu())
        if emb is not None:
            e = out["embedding"]
            e = torch.cat([e, e[..., :1].expand(*e.shape[:-1], 3 - e.shape[-1])], -1) if e.shape[-1] < 3 else e
            parts["embedding"].append((e + (1 - a)).clamp(0, 1).cpu())
        parts["normal"].append(((out["normal"] + 1) / 2 * out["mask"] + (1 - out["mask"])).clamp(0, 1).cpu())
    return {k: torch.cat(x) for k, x in parts.items() if x}


def render_sheet(mesh: Mesh, cfg: ViewsConfig, device="cpu") -> np.ndarray:
    """(3·(r+pad)+pad, 4·(r+pad)+pad, 3) uint8 sheet (2 rows when E = 0), r = ``cfg.resolution``."""
    cams = orthogonal_eval_rig(resolution=cfg.resolution)
    imgs = render_mesh(mesh, cams, device)
    rows = [list(imgs[k]) for k in ("rgb", "embedding", "normal") if k in imgs]
    return tile_grid(rows, pad=cfg.pad)


def save_sheet(mesh: Mesh, cfg: ViewsConfig, path: Path, device="cpu") -> Path:
    save_png(path, render_sheet(mesh, cfg, device))
    return path


def render_turntable(mesh: Mesh, cfg: ViewsConfig, device="cpu") -> List[np.ndarray]:
    """``turntable_frames`` RGB frames (H,W,3) uint8."""
    cams = turntable_cameras(cfg.turntable_frames, cfg.turntable_resolution, cfg.turntable_elevation_deg)
    return [to_uint8(x) for x in render_mesh(mesh, cams, device)["rgb"]]


def save_turntable(frames: List[np.ndarray], fps: int, folder: Path) -> Dict[str, Path]:
    """``turntable.gif`` (PIL) and ``turntable.mp4`` (imageio + ffmpeg, H.264), each atomically."""
    import imageio.v3 as iio
    from PIL import Image

    folder = Path(folder)
    gif, mp4 = folder / "turntable.gif", folder / "turntable.mp4"
    ims = [Image.fromarray(f) for f in frames]
    with atomic_path(gif, suffix=".gif") as tmp:
        ims[0].save(tmp, format="GIF", save_all=True, append_images=ims[1:], duration=round(1000 / fps), loop=0)
    with atomic_path(mp4, suffix=".mp4") as tmp:
        iio.imwrite(tmp, np.stack(frames), extension=".mp4", fps=fps, codec="libx264", macro_block_size=1)
    return {"turntable_gif": gif, "turntable_mp4": mp4}


__all__ = ["ViewsConfig", "render_mesh", "render_sheet", "save_sheet", "render_turntable", "save_turntable",
           "turntable_cameras"]
