"""Shared test helpers for the dense-view data tests (no tests here): a small analytic scene
source (a lit ball at the origin) so storage / resume / dataset tests run without the mesh stack."""

import torch

from moremouse.cameras import Cameras


class BallSource:
    """Renders a ball of radius ``r`` at the world origin: exact mask, depth, normals; the colour
    depends on the frame so scenes differ. ``fail_on`` raises for that frame (crash tests)."""

    def __init__(self, r: float = 0.35, fail_on=None):
        self.r, self.fail_on, self.calls = r, fail_on, 0

    def render_scene(self, frame_index: int, cameras: Cameras):
        self.calls += 1
        if self.fail_on is not None and frame_index == self.fail_on:
            raise RuntimeError(f"simulated crash at frame {frame_index}")
        o, d = cameras.pixel_rays()  # (N,P,3)
        b = (o * d).sum(-1)
        c = (o * o).sum(-1) - self.r ** 2
        disc = b * b - c
        hit = disc > 0
        tt = (-b - disc.clamp_min(0).sqrt()).where(hit, torch.zeros_like(b))
        p = o + tt[..., None] * d
        n = (p / self.r) * hit[..., None]
        zc = torch.einsum("nij,npj->npi", cameras.R, p)[..., 2] + cameras.t[:, None, 2]
        n_, h, w = len(cameras), cameras.height, cameras.width
        shape = (n_, h, w)
        mask = hit.float().reshape(*shape, 1)
        col = torch.tensor([0.2 + 0.05 * (frame_index % 10), 0.5, 0.8])
        rgb = mask * col + (1 - mask)
        emb = (n * 0.5 + 0.5).reshape(*shape, 3) * mask + (1 - mask)
        return {"rgb": rgb, "mask": mask, "depth": (zc * hit).reshape(*shape, 1), "normal": n.reshape(*shape, 3),
                "embedding": emb}


def tiny_generation(**over):
    gen = {"source": {"name": "mesh_body", "background": "white", "center": "origin"},
           "renderer": {"name": "mesh"}, "num_frames": 12, "seed": 0, "resolution": 32, "radius": 2.22,
           "fov_deg": 29.86, "train": {"max_frames": 3, "sets_per_frame": 2, "views_per_scene": 4,
                                       "include_poles": True},
           "eval": {"max_frames": 2, "views": ["front", "back", "left", "right"]}, "scenes_per_shard": 2}
    gen.update(over)
    return gen


def centred_square_mask(cameras: Cameras, k: int) -> torch.Tensor:
    """(V, H, W, 1) mask of ``cameras``' views: 1 on rows H//k .. (k-1)·H//k and the same columns."""
    v, h, w = len(cameras), cameras.height, cameras.width
    mask = torch.zeros(v, h, w, 1)
    mask[:, h // k: (k - 1) * h // k, w // k: (k - 1) * w // k] = 1
    return mask
