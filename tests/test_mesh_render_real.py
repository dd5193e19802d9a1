"""MeshRenderer on the real MAMMAL fit of markerless_mouse_1 frame 0 with the DANNCE calibration.

The six 640x569 tiles are undistorted frames, so distortion is off; the DANNCE raw-video
intrinsics are only an approximation for them (frame0_mammal/SOURCE.md: "a few px off").
Thresholds, measured on this data (2026-12): inside/ring mean-intensity ratio 0.32-0.43 per view
(test: < 0.6); IoU of the mask with a dark-pixel segmentation within 6 px of it 0.56-0.78
(test: > 0.5; the dark arena wall behind the mouse and the calibration offset keep it below 1).
"""

from __future__ import annotations

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from moremouse.render.mesh import MeshRenderer

BASE = "real/markerless_mouse_1/frame0_mammal"


pytestmark = pytest.mark.usefixtures("one_thread")


def _dilate(m: torch.Tensor, rad: int) -> torch.Tensor:
    return F.max_pool2d(m[None, None].float(), 2 * rad + 1, 1, rad)[0, 0] > 0


@pytest.mark.assets(f"{BASE}/mammal_fits_world_mm/mouse_frame0.obj", "real/markerless_mouse_1/cameras.json",
                    *(f"{BASE}/frame0_6views_640x569/view{k}_orig.png" for k in range(6)))
def test_mammal_fit_masks_land_on_the_mouse(tmp_path, assets_root):
    trimesh = pytest.importorskip("trimesh")
    from PIL import Image

    from moremouse.cameras import read_dannce_json

    obj = assets_root / BASE / "mammal_fits_world_mm" / "mouse_frame0.obj"
    cams = read_dannce_json(str(assets_root / "real/markerless_mouse_1/cameras.json")).resized(640, 569)
    mesh = trimesh.load(str(obj), process=False, force="mesh")
    mesh.merge_vertices(merge_tex=True, merge_norm=True)  # undo the OBJ's UV-seam vertex split
    assert mesh.faces.shape == (28800, 3)
    out = MeshRenderer(distort=False, background=0.0)(torch.tensor(mesh.vertices, dtype=torch.float32),
                                                       torch.tensor(mesh.faces), cams)
    tiles = []
    for k in range(6):
        rgb = np.asarray(Image.open(assets_root / BASE / f"frame0_6views_640x569/view{k}_orig.png").convert("RGB"))
        img = torch.from_numpy(rgb.astype(np.float32) / 255).mean(-1)
        mask = out["mask"][k, ..., 0] > 0
        assert 3000 < int(mask.sum()) < 0.2 * mask.numel(), int(mask.sum())
        ring = _dilate(mask, 20) & ~_dilate(mask, 5)
        ratio = float(img[mask].mean() / img[ring].mean())
        roi = _dilate(mask, 6)
        thr = 0.5 * (img[mask].median() + img[roi & ~mask].median())
        seg = (img < thr) & roi
        iou = float((seg & mask).sum() / (seg | mask).sum())
        assert ratio < 0.6 and iou > 0.5, (k, ratio, iou)
        ov = rgb.astype(np.float32) / 255
        a = out["alpha"][k].numpy()
        tiles.append(ov * (1 - 0.5 * a) + 0.5 * a * np.array([1.0, 0.0, 0.0]))
    grid = np.concatenate([np.concatenate(tiles[:3], 1), np.concatenate(tiles[3:], 1)], 0)
    path = tmp_path / "mammal_frame0_overlay.png"
    Image.fromarray((grid * 255).round().astype(np.uint8)).save(path)
    assert path.stat().st_size > 0
