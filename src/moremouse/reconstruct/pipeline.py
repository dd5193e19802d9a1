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
from .keypoint_outputs import write_frame_keypoints
from .mesh import export_mesh, extract_mesh
from .views import render_sheet, render_turntable, save_turntable

#: timing keys of frames.json (seconds); ``read`` and ``segment`` are parts of ``preprocess``
TIMING_KEYS = ("read", "segment", "preprocess", "pose", "encode", "mesh", "renders", "export", "total")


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
        self.t["total"] = sum(self.t[k] for k in ("preprocess", "pose", "encode", "mesh", "renders", "export"))
        return {k: round(v, 4) for k, v in self.t.items()}


class FramePipeline:
    """The network and the resolved preprocessing settings (``preprocess_settings``) for a run."""

    def __init__(self, net: Any, settings: Dict[str, Any], cfg: ReconstructConfig, estimator: Any = None):
        self.net, self.settings, self.cfg, self.device = net, settings, cfg, cfg.device
        self.estimator = estimator
        if estimator is None and (cfg.camera.viewpoint == "estimate" or cfg.pose.keypoints):
            from ..pose.checkpoint import default_pose_checkpoint, load_pose_estimator

            self.estimator = load_pose_estimator(cfg.pose.estimator or default_pose_checkpoint())

    def estimate(self, rgb: np.ndarray, mask: np.ndarray):
        """The frame's :class:`moremouse.pose.infer.FramePose` (None without an estimator)."""
        if self.estimator is None:
            return None
        from ..pose.infer import estimate_pose

        img = torch.from_numpy(np.array(rgb, dtype=np.float32)) / 255.0
        m = torch.from_numpy(np.ascontiguousarray(mask, np.float32))[..., None]
        return estimate_pose(self.estimator, img, m, torch.tensor(self.settings["background"], dtype=torch.float32))

    def preprocess(self, rgb: np.ndarray, mask: np.ndarray, pose: Any = None):
        """(image (H',W',3), mask (H',W',1), input Cameras, camera record) of a photo (H,W,3) uint8
        and its mask (H,W) float32; ``pose``: the frame's estimate (``camera.viewpoint: estimate``)."""
        s = self.settings
        img = torch.from_numpy(np.array(rgb, dtype=np.float32)) / 255.0
        m = torch.from_numpy(np.ascontiguousarray(mask, np.float32))[..., None]
        size = tuple(s["input_size"])
        bg = torch.tensor(s["background"], dtype=torch.float32)
        pre, pre_m, A = preprocess_input(img, m, fraction=s["input_fraction"], out_size=size, background=bg,
                                         apply_mask=self.cfg.preprocess.mask_input)
        centroid, extent = mask_centroid_extent(m[None])
        cam, info = input_camera(self.cfg.camera, rgb.shape[:2], centroid[0], float(extent[0]), A, size, pose)
        if pose is not None:
            info["pose_confidence"] = round(pose.direction_confidence, 4)
        return pre, pre_m, cam, info

    @torch.no_grad()
    def run(self, rgb: np.ndarray, mask: np.ndarray, folder: Path, timer: Timer) -> Dict[str, Any]:
        """Reconstruct one frame into ``folder``; returns its record (mesh, camera, outputs)."""
        cfg, net, dev = self.cfg, self.net, self.device
        with timer("pose"):
            pose = self.estimate(rgb, mask)
        with timer("preprocess"):
            pre, pre_m, cam, cam_info = self.preprocess(rgb, mask, pose)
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
            kp = None
            if pose is not None and cfg.pose.keypoints:
                kp = self.keypoint_record(pose, cam_info, rgb.shape[:2])
                files.update(write_frame_keypoints(folder, kp, rgb))
        extra = {} if kp is None else {"keypoints": kp}
        return {**extra, "mesh": {"method": mesh.method, "vertices": int(len(mesh.verts)), "faces": int(len(mesh.faces)),
                         "embedding_channels": 0 if mesh.embedding is None else int(mesh.embedding.shape[1]),
                         "bounds": [mesh.verts.min(0).tolist(), mesh.verts.max(0).tolist()],
                         "stats": _jsonable(mesh.stats)},
                "camera": cam_info, "outputs": sorted(p.name for p in files.values())}

    def keypoint_record(self, pose: Any, cam_info: Dict[str, Any], size_hw) -> Dict[str, Any]:
        """The frame's keypoint record (format: :mod:`moremouse.reconstruct.keypoint_outputs`):
        the estimated posed body's 22 keypoints in the scene frame, the input camera's frame, the
        rig's world (mm, with a calibration) and the source photo's pixels."""
        from ..body.keypoints import MOUSE22_NAMES
        from ..cameras import PAPER_MM_TO_UNIT

        X = pose.keypoints.double()
        R = torch.tensor(cam_info["R"], dtype=torch.float64)
        t = torch.tensor(cam_info["t"], dtype=torch.float64)
        Xc = X @ R.T + t
        K = torch.tensor(cam_info["K_source"], dtype=torch.float64)
        uvw = Xc @ K.T
        uv = uvw[:, :2] / uvw[:, 2:].clamp_min(1e-9)
        world = None
        if cam_info.get("mode") == "calibration":
            Mt = torch.tensor(cam_info.get("animal_to_world", torch.eye(3).tolist()), dtype=torch.float64)
            world = (X / PAPER_MM_TO_UNIT) @ Mt.T + torch.tensor(cam_info["subject_mm"], dtype=torch.float64)
        return {"names": list(MOUSE22_NAMES), "scene": X.numpy(), "camera_frame": Xc.numpy(),
                "world_mm": None if world is None else world.numpy(), "image_px": uv.numpy(), "visible": None}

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
