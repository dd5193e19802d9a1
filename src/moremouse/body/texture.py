"""Procedural C57BL/6 texture: near-black fur with subtle noise, pinkish hairless parts."""

from __future__ import annotations

import numpy as np

FUR_RGB = np.array([0.045, 0.040, 0.038])  # near-black fur
SKIN_RGB = np.array([0.78, 0.52, 0.50])  # pink ears / paws / tail / snout


def fur_noise(size: int, seed: int = 0) -> np.ndarray:
    """(size,size) multi-scale noise in about [-1,1] (fine hair streaks + coarse patches)."""
    from scipy.ndimage import gaussian_filter  # scipy imports lazily: registry load stays fast

    rng = np.random.default_rng(seed)
    fine = gaussian_filter(rng.standard_normal((size, size)), sigma=(0.6, 2.0), mode="wrap")
    coarse = gaussian_filter(rng.standard_normal((size, size)), sigma=size / 24, mode="wrap")
    n = fine / (fine.std() + 1e-8) * 0.6 + coarse / (coarse.std() + 1e-8) * 0.4
    return np.clip(n / 2.5, -1, 1)


def fur_texture(uvs: np.ndarray, pink_per_uv: np.ndarray, size: int = 512, seed: int = 0) -> np.ndarray:
    """Texture image (size,size,3) in [0,1] for a UV layout.

    Args:
        uvs: (T,2) texture coordinates in [0,1] (v up: row = (1-v)·size).
        pink_per_uv: (T,) in [0,1], how hairless (pink) the surface at each UV is.
    Each texel takes the pinkness of its nearest UV sample (smoothed), so the same generator
    works for any UV atlas.
    """
    from scipy.ndimage import gaussian_filter, zoom
    from scipy.spatial import cKDTree

    uvs = np.asarray(uvs, dtype=np.float64)
    pink = np.asarray(pink_per_uv, dtype=np.float64)
    if uvs.ndim != 2 or uvs.shape[1] != 2 or len(pink) != len(uvs):
        raise ValueError(f"fur_texture needs uvs (T,2) and pink (T,), got {uvs.shape} and {pink.shape}")
    # the pink mask is smooth: look it up on a coarse grid and upsample (the lookup dominates cost)
    m = min(size, 192)
    c = (np.arange(m) + 0.5) / m
    uu, vv = np.meshgrid(c, 1.0 - c)  # rows go down in the image, v goes up
    if len(uvs):
        _, idx = cKDTree(uvs).query(np.stack([uu.ravel(), vv.ravel()], 1), k=1)
        p = pink[idx].reshape(m, m)
    else:
        p = np.zeros((m, m))
    p = zoom(gaussian_filter(p, sigma=0.7), size / m, order=1)[:size, :size]
    p = np.clip(p, 0, 1)[..., None]
    n = fur_noise(size, seed)[..., None]
    fur = FUR_RGB * (1.0 + 0.5 * n)
    skin = SKIN_RGB * (1.0 + 0.08 * n)
    return np.clip(fur * (1 - p) + skin * p, 0, 1).astype(np.float32)


#: textures among the real assets, in MAMMAL's UV layout: name -> (path under the assets dir, row order).
#: ``real``: baked from real markerless_mouse_1 frames by kafkapple's pipeline (SOURCE.md beside it). Its
#: rows run with v downwards: rendered that way, its luminance correlates 0.75 (6-view mean) with the
#: real frame-0 tiles inside the fit's mask against 0.29 read v-up (docs/fit_mesh.md).
MAMMAL_UV_TEXTURES = {
    "real": ("real/markerless_mouse_1/frame0_mammal/mammal_uv_texture_512_from_real_frames.png", "v_down"),
}
#: how an image's rows map to the UV v axis: v_up = row 0 is v = 1 (OBJ convention, the renderer's);
#: v_down = row 0 is v = 0
TEXTURE_ROWS = ("v_up", "v_down")


def load_uv_texture(spec, rows=None) -> np.ndarray:
    """A texture image for a body's UVs -> (H,W,3) float32 in [0,1], rows in the renderer's v-up order.

    Args:
        spec: a name of :data:`MAMMAL_UV_TEXTURES` (read from the real-asset folder, never copied) or
            an image path.
        rows: ``v_up`` / ``v_down`` (:data:`TEXTURE_ROWS`); None = the named texture's own order, v_up
            for a path. A v_down image is flipped vertically.
    A missing or unreadable image is one :class:`~moremouse.errors.InputError` line.
    """
    from ..errors import ConfigError
    from ..utils.images import read_image
    from ..utils.paths import asset

    if rows is not None and rows not in TEXTURE_ROWS:
        raise ConfigError(f"texture_rows must be one of {', '.join(TEXTURE_ROWS)} or null, got {rows!r}")
    if str(spec) in MAMMAL_UV_TEXTURES:
        rel, own = MAMMAL_UV_TEXTURES[str(spec)]
        path, rows = asset(rel), rows or own
    else:
        path, rows = spec, rows or "v_up"
    img = read_image(path, "texture image", channels=3)
    return np.ascontiguousarray(img[::-1]) if rows == "v_down" else img


def fur_texture_for(model, size: int = 512, seed: int = 0) -> np.ndarray:
    """Texture for a body model with uvs/uv_faces/faces/skin_weights and ``pink_weight()``."""
    pink_v = model.pink_weight().detach().cpu().numpy()
    faces = model.faces.cpu().numpy()
    uv_faces = model.uv_faces.cpu().numpy()
    pink_uv = np.zeros(model.uvs.shape[0])
    pink_uv[uv_faces.ravel()] = pink_v[faces.ravel()]
    return fur_texture(model.uvs.cpu().numpy(), pink_uv, size=size, seed=seed)


__all__ = ["fur_texture", "fur_texture_for", "fur_noise", "load_uv_texture", "FUR_RGB", "SKIN_RGB",
           "MAMMAL_UV_TEXTURES", "TEXTURE_ROWS"]
