"""Build a capture folder from the real markerless_mouse_1 frame-0 assets.

Images: the six undistorted 640x569 tiles ``frame0_6views_640x569/view{k}_orig.png`` (view k =
DANNCE ``Camera{k+1}``). Cameras: the DANNCE calibration (``cameras.json``) scaled to 640x569 with
the distortion dropped, because the tiles are already undistorted (see the asset's SOURCE.md: a
few px off, MAMMAL's exact undistorted intrinsics are not public). Vertices: the MAMMAL fit
``mammal_fits_world_mm/mouse_frame0.obj`` (DANNCE world, mm). Masks are *fit-derived*: the fitted
mesh rendered with the mesh renderer, not a segmentation of the pixels.

    python -m moremouse.capture.real OUT_DIR [--assets DIR]
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path
from typing import Dict, Optional

import numpy as np
import torch

from ..errors import InputError, RunDirError
from ..cameras import Cameras, read_dannce_json
from ..utils.obj import read_obj_mesh
from ..utils.paths import asset
from .layout import read_png
from .writer import CaptureWriter

MOUSE1 = "real/markerless_mouse_1"
FRAME0 = f"{MOUSE1}/frame0_mammal"
TILE_SIZE = (640, 569)


def frame0_cameras(assets_root: Optional[os.PathLike] = None) -> Cameras:
    """The 6 DANNCE cameras at the 640x569 tile size, without distortion."""
    path = Path(assets_root) / MOUSE1 / "cameras.json" if assets_root else asset(f"{MOUSE1}/cameras.json")
    cams = read_dannce_json(str(path)).resized(*TILE_SIZE)
    return Cameras(cams.K, cams.R, cams.t, cams.width, cams.height, None, list(cams.names), cams.near, cams.far)


def frame0_dir(assets_root: Optional[os.PathLike] = None) -> Path:
    """The ``real/markerless_mouse_1/frame0_mammal`` folder (a clear error when it is absent)."""
    return Path(assets_root) / FRAME0 if assets_root else asset(FRAME0)


def load_frame0_fit(assets_root: Optional[os.PathLike] = None) -> Dict[str, np.ndarray]:
    """The MAMMAL fit ``mouse_frame0.obj``: vertices (14522,3) in DANNCE world mm, faces, uvs, uv_faces."""
    return read_obj_mesh(frame0_dir(assets_root) / "mammal_fits_world_mm" / "mouse_frame0.obj", what="MAMMAL fit")


def load_frame0_tiles(assets_root: Optional[os.PathLike] = None, num_views: int = 6) -> np.ndarray:
    """(num_views, 569, 640, 3) uint8: the undistorted ``view{k}_orig.png`` tiles (label at the top left)."""
    base = frame0_dir(assets_root) / "frame0_6views_640x569"
    images = np.stack([read_png(base / f"view{k}_orig.png") for k in range(num_views)])
    if images.shape[1:3] != (TILE_SIZE[1], TILE_SIZE[0]):
        raise InputError(f"{base}: tiles are {images.shape[2]}x{images.shape[1]}, expected {TILE_SIZE}")
    return images


def render_fit_masks(vertices: torch.Tensor, faces: torch.Tensor, cams: Cameras, renderer=None,
                     threshold: float = 0.5) -> torch.Tensor:
    """(N,H,W,1) 0/1 masks of a mesh seen by ``cams``: by default the hard z-buffer coverage of the
    mesh renderer (:func:`moremouse.render.mesh.silhouette_masks`, every face: enough for masks and
    ~10x faster than the soft silhouette); with a ``renderer``, its alpha above ``threshold``."""
    with torch.no_grad():
        if renderer is None:
            from ..render.mesh import silhouette_masks

            return silhouette_masks(vertices, faces, cams, cull=False)[..., None].float()
        r = renderer(vertices, faces, cams)
    return (r["alpha"] > threshold).float()


def import_frame0_real(out: os.PathLike, assets_root: Optional[os.PathLike] = None, renderer=None,
                       mask_threshold: float = 0.5, size: Optional[tuple] = None,
                       pose: Optional[Dict[str, np.ndarray]] = None) -> Path:
    """Write markerless_mouse_1 frame 0 as a one-frame capture in ``out`` (resumable: a complete
    folder is left as it is). Returns the capture folder.

    size: optional (width, height) to store the tiles at (area-resampled; cameras rescaled, masks
    rendered at that size); pose: optional Ψ arrays (``PoseParams.to_numpy_dict()``, e.g. from
    :func:`moremouse.capture.real_pose.frame0_pose`) stored in ``params/000000.npz`` beside the vertices."""
    base = frame0_dir(assets_root)
    if Path(base).resolve().parents[2] in [Path(out).resolve(), *Path(out).resolve().parents]:
        raise RunDirError(f"refusing to write the capture {out} inside the asset folder {base.parents[2]}")
    cams = frame0_cameras(assets_root)
    if size is not None:
        cams = cams.resized(int(size[0]), int(size[1]))
    mesh = load_frame0_fit(assets_root)
    meta = {
        "num_frames": 1, "fps": 100.0, "source": "real:markerless_mouse_1 (DANNCE), frame 0, undistorted 640x569 tiles",
        "frame_numbers": [0],
        "mask_source": "fit-derived: MAMMAL fit mouse_frame0.obj rendered with the mesh renderer",
        "params_source": "vertices of the MAMMAL 6-view fit (DANNCE world, mm); no pose parameters",
        "camera_note": "DANNCE calibration scaled to 640x569, distortion dropped (tiles are undistorted)",
        "image_note": "each tile has a white 'View k - Original' label at the top left",
    }
    mesh_arrays = {k: mesh[k] for k in ("faces", "uvs", "uv_faces") if k in mesh}
    settings = {"importer": "markerless_mouse_1_frame0", "version": 1}
    if size is not None or pose is not None:  # the original folders keep their settings (resumable)
        settings.update(size=[cams.width, cams.height], pose=pose is not None)
    if size is not None:
        meta["camera_note"] = (f"DANNCE calibration scaled to {cams.width}x{cams.height}, distortion dropped (tiles are "
                               "undistorted and area-resampled from 640x569)")
    if pose is not None:
        meta["params_source"] = ("Ψ fitted to the MAMMAL 6-view fit (moremouse.body.fit_mesh, body mammal) + its "
                                 "vertices (DANNCE world, mm)")
    writer = CaptureWriter(out, cams, meta, settings=settings, masks=True, params=True, mesh=mesh_arrays)
    if writer.is_complete(0):
        return writer.layout.root
    images = load_frame0_tiles(assets_root, len(cams))
    if size is not None:
        images = _resize_tiles(images, cams.width, cams.height)
    masks = render_fit_masks(torch.from_numpy(mesh["vertices"]), torch.from_numpy(mesh["faces"]), cams, renderer,
                             mask_threshold)
    writer.write_frame(0, images, masks, {"vertices": mesh["vertices"], **(pose or {})})
    writer.write_summary()
    return writer.layout.root


def _resize_tiles(images: np.ndarray, width: int, height: int) -> np.ndarray:
    """(N,H,W,3) uint8 -> (N,height,width,3) uint8, area-resampled."""
    x = torch.from_numpy(images).permute(0, 3, 1, 2).float()
    x = torch.nn.functional.interpolate(x, size=(height, width), mode="area")
    return x.round().clamp(0, 255).to(torch.uint8).permute(0, 2, 3, 1).numpy()


def main(argv=None) -> None:
    p = argparse.ArgumentParser(prog="python -m moremouse.capture.real", description=__doc__.split("\n\n")[0])
    p.add_argument("out", help="capture folder to create (never beside the assets)")
    p.add_argument("--assets", default=None, help="folder holding real/ (default: shared/assets lookup)")
    p.add_argument("--preview", action="store_true", help="also write preview.png")
    a = p.parse_args(argv)
    try:
        root = import_frame0_real(a.out, a.assets)
        if a.preview:
            from .loader import CaptureSequence
            from .preview import write_preview

            write_preview(CaptureSequence(root))
    except (FileNotFoundError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        sys.exit(2)
    print(root)


if __name__ == "__main__":
    main()
