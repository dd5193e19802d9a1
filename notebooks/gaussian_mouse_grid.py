"""Example: splat the procedural mouse as 3D Gaussians into the paper's 64-view sphere rig.

Gaussians are sampled area-uniformly on the rest-pose mesh, coloured from its texture (UV
lookup), scaled by 1/180 (PAPER_MM_TO_UNIT), centred at the origin and rendered with the
``gaussians`` renderer; the 64 views are tiled into an 8×8 PNG grid.

    .venv/bin/python notebooks/gaussian_mouse_grid.py [out.png] [--num 30000] [--res 128]
"""

from __future__ import annotations

import argparse
import math
import os
import time

import torch
import torch.nn.functional as F

from moremouse.cameras import PAPER_MM_TO_UNIT, sphere_rig
from moremouse.registry import build
from moremouse.utils.images import save_png, tile_grid


def sample_surface(body, n: int, seed: int = 0):
    """Area-uniform surface samples of the rest mesh: points (n,3) mm, colours (n,3), mean spacing (mm)."""
    g = torch.Generator().manual_seed(seed)
    V, Fc = body.rest_vertices.float(), body.faces.long()
    tri = V[Fc]  # (F,3,3)
    area = 0.5 * torch.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0], dim=-1).norm(dim=-1)
    face = torch.multinomial(area, n, replacement=True, generator=g)
    u, v = torch.rand(n, generator=g), torch.rand(n, generator=g)
    flip = u + v > 1  # fold the unit square onto the triangle
    u, v = torch.where(flip, 1 - u, u), torch.where(flip, 1 - v, v)
    bary = torch.stack([1 - u - v, u, v], -1)  # (n,3)
    pts = (tri[face] * bary[..., None]).sum(1)
    uv = (body.uvs.float()[body.uv_faces.long()[face]] * bary[..., None]).sum(1)  # (n,2) in [0,1]
    tex = body.texture.float().permute(2, 0, 1)[None]  # (1,3,H,W)
    # UV v runs bottom-up (OBJ convention); grid_sample wants y top-down in [-1,1].
    grid = torch.stack([uv[:, 0] * 2 - 1, 1 - uv[:, 1] * 2], -1)[None, None]
    colors = F.grid_sample(tex, grid, align_corners=False, mode="bilinear")[0, :, 0].T.clamp(0, 1)
    spacing = math.sqrt(float(area.sum()) / n)
    return pts, colors, spacing


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", nargs="?", default=os.path.join("outputs", "gaussian_mouse_grid.png"))
    ap.add_argument("--num", type=int, default=30000, help="number of Gaussians")
    ap.add_argument("--res", type=int, default=128, help="view resolution")
    ap.add_argument("--backend", default="auto")
    args = ap.parse_args()

    body = build("body", "procedural")
    pts, colors, spacing = sample_surface(body, args.num)
    means = (pts - pts.mean(0)) * PAPER_MM_TO_UNIT  # centred, paper units
    n = means.shape[0]
    quats = torch.zeros(n, 4)
    quats[:, 0] = 1.0
    scales = torch.full((n, 3), 0.6 * spacing * PAPER_MM_TO_UNIT)  # overlapping isotropic splats
    opacities = torch.full((n,), 0.9)
    cams = sphere_rig(64, resolution=args.res)
    renderer = build("renderer", "gaussians", backend=args.backend)
    t0 = time.perf_counter()
    with torch.no_grad():
        imgs = []
        for i in range(0, len(cams), 8):  # 8 views at a time keeps memory small
            imgs.append(renderer(means, quats, scales, opacities, colors, cams[list(range(i, i + 8))],
                                 backgrounds=torch.ones(3))["colors"])
        img = torch.cat(imgs)  # (64,H,W,3)
    dt = time.perf_counter() - t0
    H, W = img.shape[1:3]
    save_png(args.out, tile_grid([list(img[r:r + 8]) for r in range(0, 64, 8)], pad=0))
    print(f"{n} Gaussians, 64 views at {W}x{H} in {dt:.1f}s -> {args.out}")


if __name__ == "__main__":
    main()
