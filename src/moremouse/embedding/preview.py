"""Preview image of a vertex-coloured mesh: front / side / top views side by side.

``renderer="pil"`` (default): a painter's-algorithm rasteriser (PIL polygons sorted back to front,
orthographic), well under a second for MAMMAL. ``renderer="mesh"``: the registered ``mesh``
renderer (perspective, z-buffered, paper camera), much slower on CPU; falls back to PIL if absent.
Both add two-sided Lambert shading so the shape reads; good enough to eyeball the colours.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from ..errors import ConfigError
from ..utils.images import save_png, tile_grid

log = logging.getLogger(__name__)

#: (name, viewing direction = from the eye towards the mesh, image-right axis, image-up axis)
#: in the canonical frame (z up, head towards −y, +x = animal's left).
VIEWS = (
    ("front", np.array([0.0, 1.0, 0.0]), np.array([1.0, 0.0, 0.0]), np.array([0.0, 0.0, 1.0])),
    ("side", np.array([-1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0]), np.array([0.0, 0.0, 1.0])),
    ("top", np.array([0.0, 0.0, -1.0]), np.array([-1.0, 0.0, 0.0]), np.array([0.0, -1.0, 0.0])),
)


def render_views(vertices, faces, colors, size: int = 384, background=(0, 0, 0)):
    """Args: vertices (V,3), faces (F,3), colors (V,3) in [0,1]. Returns a PIL RGB image of
    width 3·size and height size (front, side, top)."""
    from PIL import Image, ImageDraw

    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    c = np.clip(np.asarray(colors, dtype=np.float64), 0.0, 1.0)
    if c.shape != v.shape:
        raise ValueError(f"colors must have shape {v.shape} like the vertices, got {c.shape}")
    v = v - 0.5 * (v.min(0) + v.max(0))
    half = float(np.abs(v).max()) * 1.05 or 1.0
    tri = v[f]  # (F,3,3)
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    n /= np.linalg.norm(n, axis=1, keepdims=True).clip(1e-12)
    fcol = c[f].mean(1)  # (F,3) flat colour per face
    views = []
    for _, look, right, up in VIEWS:
        img = Image.new("RGB", (size, size), tuple(background))
        draw = ImageDraw.Draw(img)
        px = (0.5 + 0.5 * (tri @ right) / half) * (size - 1)
        py = (0.5 - 0.5 * (tri @ up) / half) * (size - 1)
        depth = (tri @ look).mean(1)  # larger = farther from the eye
        shade = 0.45 + 0.55 * np.abs(n @ look)  # two-sided: the mesh has open boundaries
        rgb = np.clip(fcol * shade[:, None] * 255.0, 0, 255).astype(np.uint8)
        for i in np.argsort(-depth):
            draw.polygon([(px[i, 0], py[i, 0]), (px[i, 1], py[i, 1]), (px[i, 2], py[i, 2])], fill=tuple(rgb[i]))
        views.append(np.asarray(img))
    return Image.fromarray(tile_grid([views], pad=0), "RGB")


def render_views_mesh_renderer(vertices, faces, colors, size: int = 384):
    """Same layout as :func:`render_views`, drawn by the registered ``mesh`` renderer."""
    import torch
    from PIL import Image

    from ..cameras import PAPER_FOV_DEG, PAPER_RADIUS, Cameras
    from ..cameras.rigs import intrinsics_from_fov, look_at
    from ..registry import build

    v = torch.as_tensor(np.asarray(vertices), dtype=torch.float32)
    v = v - 0.5 * (v.min(0).values + v.max(0).values)
    v = v * (0.55 / float(v.norm(dim=1).max().clamp_min(1e-12)))  # fits the paper camera's field of view
    dirs = torch.tensor(np.stack([-vw[1] for vw in VIEWS]), dtype=torch.float32)  # origin -> eye
    R, t = look_at(PAPER_RADIUS * dirs)
    cams = Cameras(intrinsics_from_fov(PAPER_FOV_DEG, size, size, len(VIEWS)), R, t, size, size, None,
                   [vw[0] for vw in VIEWS], near=PAPER_RADIUS - 1.5, far=PAPER_RADIUS + 1.5)
    out = build("renderer", "mesh")(v, torch.as_tensor(np.asarray(faces), dtype=torch.long), cams,
                                    vertex_colors=torch.as_tensor(np.asarray(colors), dtype=torch.float32))
    shade = 0.45 + 0.55 * (out["normal"] * dirs[:, None, None, :]).sum(-1, keepdim=True).abs()
    rgb = (out["rgb"] * torch.where(out["mask"] > 0, shade, torch.ones_like(shade))).clamp(0, 1)
    return Image.fromarray(tile_grid([list(rgb)], pad=0), "RGB")


def save_preview(path, vertices, faces, colors, size: int = 384, renderer: str = "pil") -> Path:
    """Render the three views ("pil" or "mesh" renderer) and write them atomically as PNG to ``path``."""
    from ..registry import RegistryError

    if renderer not in ("pil", "mesh"):
        raise ConfigError(f"preview renderer must be 'pil' or 'mesh', got {renderer!r}")
    path = Path(path)
    img = None
    if renderer == "mesh":
        try:
            img = render_views_mesh_renderer(vertices, faces, colors, size=size)
        except RegistryError as exc:  # no mesh renderer in this build
            log.warning("mesh renderer unavailable (%s); using the PIL preview", exc)
    if img is None:
        img = render_views(vertices, faces, colors, size=size)
    save_png(path, np.asarray(img))
    return path
