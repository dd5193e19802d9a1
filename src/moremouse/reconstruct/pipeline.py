"""One frame: preprocess (as in training) -> encode -> mesh -> novel views -> files.

Every output goes into a fresh folder that the runner renames into place when the frame is
complete (:mod:`moremouse.reconstruct.runs`); each file is also written atomically.
"""

from __future__ import annotations

import time
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Dict

import numpy as np
import torch

from ..data.preprocess import mask_centroid_extent, preprocess_input
from ..utils.images import save_png
from .camera import input_camera
from .config import ReconstructConfig
from .mesh import export_mesh, extract_mesh
from .views import render_sheet, render_turntable, save_turntable

#: timing keys of frames.json (seconds); ``read`` and ``segment`` are parts of ``preprocess``
TIMING_KEYS = ("read", "segment", "preprocess", "encode", "mesh", "renders", "export", "total")


class EmptyMeshError(RuntimeError):
    """The network's surface is empty (or fills the whole cube) at the chosen level."""


class Timer:
    """``with timer("encode"): ...`` accumulates seconds per key (CUDA synchronised)."""

    def __init__(self, device: str):
        self.t: Dict[str, float] = {k: 0.0 for k in TIMING_KEYS}
        self.cuda = str(device).startswith("cuda")

    @contextmanager
    def __call__(self, key: str):
        if self.cuda:
            torch.cuda.synchronize()
        t0 = time.perf_counter()
        try:
            yield
        finally:
            if self.cuda:
                torch.cuda.synchronize()
            self.t[key] += time.perf_counter() - t0

    def done(self) -> Dict[str, float]:
        """Rounded seconds; ``preprocess`` includes ``read`` and ``segment``, ``total`` is the sum of
        preprocess, encode, mesh, renders and export."""
        self.t["preprocess"] += self.t["read"] + self.t["segment"]
        self.t["total"] = sum(self.t[k] for k in ("preprocess", "encode", "mesh", "renders", "export"))
        return {k: round(v, 4) for k, v in self.t.items()}


class FramePipeline:
    """The network and the resolved preprocessing settings (``preprocess_settings``) for a run."""

    def __init__(self, net: Any, settings: Dict[str, Any], cfg: ReconstructConfig):
        self.net, self.settings, self.cfg, self.device = net, settings, cfg, cfg.device

    def preprocess(self, rgb: np.ndarray, mask: np.ndarray):
        """(image (H',W',3), mask (H',W',1), input Cameras, camera record) of a photo (H,W,3) uint8
        and its mask (H,W) float32."""
        s = self.settings
        img = torch.from_numpy(np.array(rgb, dtype=np.float32)) / 255.0
        m = torch.from_numpy(np.ascontiguousarray(mask, np.float32))[..., None]
        size = tuple(s["input_size"])
        bg = torch.tensor(s["background"], dtype=torch.float32)
        pre, pre_m, A = preprocess_input(img, m, fraction=s["input_fraction"], out_size=size, background=bg,
                                         apply_mask=self.cfg.preprocess.mask_input)
        centroid, extent = mask_centroid_extent(m[None])
        cam, info = input_camera(self.cfg.camera, rgb.shape[:2], centroid[0], float(extent[0]), A, size)
        return pre, pre_m, cam, info

    @torch.no_grad()
    def run(self, rgb: np.ndarray, mask: np.ndarray, folder: Path, timer: Timer) -> Dict[str, Any]:
        """Reconstruct one frame into ``folder``; returns its record (mesh, camera, outputs)."""
        cfg, net, dev = self.cfg, self.net, self.device
        with timer("preprocess"):
            pre, pre_m, cam, cam_info = self.preprocess(rgb, mask)
        with timer("encode"):
            R = cam.R.to(dev)
            tri = net.encode(pre[None].to(dev), cam.K.to(dev), cam.t.to(dev), R)
        with timer("mesh"):
            mesh = extract_mesh(net, tri, R, cfg.mesh)
            if len(mesh.faces) == 0:
                raise EmptyMeshError(f"no surface at density level {cfg.mesh.level} ({mesh.method}: "
                                     f"{mesh.stats.get('reason') or 'no faces'}); try another mesh.level")
        with timer("renders"):
            sheet = render_sheet(mesh, cfg.views, dev)
            turn = render_turntable(mesh, cfg.views, dev) if cfg.turntable else None
        with timer("export"):
            files = self._export(folder, pre, pre_m, mask, mesh, sheet, turn)
        return {"mesh": {"method": mesh.method, "vertices": int(len(mesh.verts)), "faces": int(len(mesh.faces)),
                         "embedding_channels": 0 if mesh.embedding is None else int(mesh.embedding.shape[1]),
                         "bounds": [mesh.verts.min(0).tolist(), mesh.verts.max(0).tolist()],
                         "stats": _jsonable(mesh.stats)},
                "camera": cam_info, "outputs": sorted(p.name for p in files.values())}

    def _export(self, folder: Path, pre, pre_m, mask, mesh, sheet, turn) -> Dict[str, Path]:
        files = export_mesh(mesh, folder)
        for name, img in (("input", pre), ("input_mask", pre_m), ("mask", mask)):
            save_png(folder / f"{name}.png", img)
            files[name] = folder / f"{name}.png"
        save_png(folder / "views.png", sheet)
        files["views"] = folder / "views.png"
        if turn is not None:
            files.update(save_turntable(turn, self.cfg.views.turntable_fps, folder))
        return files


def _jsonable(d: Dict[str, Any]) -> Dict[str, Any]:
    out = {}
    for k, v in d.items():
        if isinstance(v, (np.generic,)):
            v = v.item()
        if isinstance(v, (str, int, float, bool)) or v is None:
            out[k] = v
    return out


__all__ = ["FramePipeline", "Timer", "TIMING_KEYS", "EmptyMeshError"]
