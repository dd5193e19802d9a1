"""An evaluation set built from a calibrated multi-view capture (the capture layout of
:mod:`moremouse.capture`, real or synthetic), for the paper's real-data protocol (Tables 1 and A1).

Every (frame, camera) pair is one *item*: that camera's image is the input, every other camera of
the frame is a target. Items need three things a capture gives in different ways:

* **Masks**: the capture's own (``masks/``; for markerless_mouse_1 frame 0 the MAMMAL fit
  projected through the DANNCE calibration), or a registered ``segmenter`` run on every image.
  The background is removed with them (composited over white), in inputs and targets alike.
* **Mouse-centred crops.** Targets are scored on crops centred on the ground-truth mask's centroid
  with its bounding extent at ``crop_fraction`` of the crop side (:func:`preprocess_input`, the
  input's own normalisation), at ``resolution``². The crop is a similarity of the image, so the
  crop's camera is exact: intrinsics ``A · K``, the capture's pose. Methods render straight into it.
* **Placement** of the capture's world in the dense-view scene frame (mouse at the origin, mm /
  180, :func:`moremouse.evaluation.real_scene.scene_cameras`). ``input_view`` models need only
  the cameras' relative extrinsics, so any placement works for them. ``world``-frame models
  reconstruct in the body's canonical frame, so the capture's world must be rotated into it:
  ``params`` (exact: the inverse of the frame's global pose Ψ_g = {r, t, s}, as the dense-view
  scenes drop it), ``fit_axis`` (estimated from the frame's fitted MAMMAL vertices:
  :func:`canonical_rotation`, ``canonical`` = body_axis | heading), ``none`` (capture axes; the
  centre is the vertex centroid or, without vertices, the least-squares intersection of the rays
  through the mask centroids). ``auto`` picks the first one the frame supports.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, Dict, List, Optional, Sequence

import numpy as np
import torch
from torch import Tensor

from ..cameras import PAPER_MM_TO_UNIT, Cameras
from ..errors import ConfigError, InputError
from ..data.preprocess import preprocess_input, transform_intrinsics

log = logging.getLogger(__name__)

PLACEMENTS = ("auto", "params", "fit_axis", "none")


@dataclass
class CaptureEvalConfig:
    """The ``real`` node of ``configs/eval.yaml`` (schema: unknown keys are refused)."""

    enabled: bool = True
    capture: Optional[str] = None  # capture folder; None = markerless_mouse_1 frame 0 imported from the assets
    frames: Optional[List[int]] = None  # frame numbers; None = every complete frame
    cameras: Optional[List[Any]] = None  # names or indices; None = all
    max_items: Optional[int] = None  # (frame, input camera) items scored; None = all
    segmenter: Optional[Dict[str, Any]] = None  # {name: <segmenter key>, ...}; None = the capture's masks
    resolution: int = 128  # side of the mouse-centred target crops methods render and are scored at
    crop_fraction: float = 0.75  # mask bounding extent / crop side (as the inputs' input_fraction)
    placement: str = "auto"
    canonical: str = "body_axis"  # fit_axis placement: body_axis (heading + pitch) | heading (yaw only)
    controls: bool = True  # blank and shuffled inputs for the methods that read their image
    preview_items: int = 6
    extra: Dict[str, Any] = field(default_factory=dict)  # recorded in the results (e.g. the capture's origin)

    def __post_init__(self) -> None:
        if self.placement not in PLACEMENTS:
            raise ConfigError(f"real.placement must be one of {', '.join(PLACEMENTS)}, got {self.placement!r}")
        if int(self.resolution) < 11:
            raise ConfigError(f"real.resolution must be >= 11 (SSIM's window), got {self.resolution}")
        if not 0 < float(self.crop_fraction) <= 1:
            raise ConfigError(f"real.crop_fraction must be in (0, 1], got {self.crop_fraction}")

    @classmethod
    def from_any(cls, cfg: Any) -> "CaptureEvalConfig":
        from ..utils.config import plain_dict

        d = plain_dict(cfg) or {}
        known = {f.name for f in fields(cls)}
        if set(d) - known:
            raise ConfigError(f"real config: unknown keys {sorted(set(d) - known)}; known {sorted(known)}")
        return cls(**d)


def triangulate_centre(masks: Tensor, cams: Cameras) -> Tensor:
    """(C,H,W,1) masks -> (3,) world point closest (least squares) to the rays through every
    non-empty mask's centroid."""
    A, b, used = torch.zeros(3, 3, dtype=torch.float64), torch.zeros(3, dtype=torch.float64), 0
    H, W = masks.shape[1:3]
    ys, xs = torch.meshgrid(torch.arange(H) + 0.5, torch.arange(W) + 0.5, indexing="ij")
    for c in range(len(cams)):
        m = masks[c, ..., 0].double()
        if m.sum() < 1:
            continue
        px = torch.stack([(m * xs).sum() / m.sum(), (m * ys).sum() / m.sum()]).float()
        o, d = cams[c:c + 1].pixel_rays(px.view(1, 1, 2))
        o, d = o[0, 0].double(), d[0, 0].double()
        P = torch.eye(3, dtype=torch.float64) - torch.outer(d, d)
        A, b, used = A + P, b + P @ o, used + 1
    if used < 2:
        raise InputError(f"cannot place the mouse: only {used} camera(s) see a mask (need 2)")
    return torch.linalg.solve(A, b).float()


def frame_placement(frame: Dict[str, Any], cams_mm: Cameras, masks: Tensor, mode: str, canonical: str,
                    assets_root: Optional[str] = None) -> Dict[str, Any]:
    """``{centroid_mm (3,), rotation M (3,3), mm_to_unit, mode, info}`` with X_scene = M (X - c) · mm_to_unit."""
    params, verts = frame.get("params"), frame.get("vertices")
    if mode == "auto":
        mode = "params" if params is not None else ("fit_axis" if verts is not None else "none")
    if mode == "params":
        if params is None:
            raise InputError(f"real.placement=params: frame {frame.get('frame_id')} has no pose parameters")
        return _params_placement(params, verts)
    if mode == "fit_axis":
        if verts is None:
            raise InputError(f"real.placement=fit_axis: frame {frame.get('frame_id')} has no fitted vertices")
        from .real_scene import canonical_rotation, mammal_parts, resolve_assets

        tail, head = mammal_parts(len(verts), resolve_assets(assets_root))
        M, info = canonical_rotation(verts.numpy(), tail, head, canonical)
        return {"centroid_mm": verts.mean(0), "rotation": torch.as_tensor(M, dtype=torch.float32),
                "mm_to_unit": PAPER_MM_TO_UNIT, "mode": f"fit_axis/{canonical}", "info": info}
    centre = verts.mean(0) if verts is not None else triangulate_centre(masks, cams_mm)
    return {"centroid_mm": centre, "rotation": torch.eye(3), "mm_to_unit": PAPER_MM_TO_UNIT, "mode": "none",
            "info": {"centre": "vertex centroid" if verts is not None else "mask-centroid rays"}}


def _params_placement(params: Any, verts: Optional[Tensor]) -> Dict[str, Any]:
    """Exact placement from Ψ_g: X_local = Rᵀ (X - t) / s; the scene centre is the local vertex
    centroid when vertices are known (``center: centroid``), else the local origin."""
    from ..geometry.rotations import axis_angle_to_matrix

    R = axis_angle_to_matrix(params.rotation[:1].float())[0]
    t, s = params.translation[0].float(), float(params.scale.reshape(-1)[0])
    c_local = torch.zeros(3) if verts is None else ((verts.float() - t) @ R).mean(0) / s
    centroid = R @ (c_local * s) + t  # the world point that becomes the scene origin
    return {"centroid_mm": centroid, "rotation": R.T.contiguous(), "mm_to_unit": PAPER_MM_TO_UNIT / s,
            "mode": "params", "info": {"scale": s}}


@dataclass
class CaptureItem:
    """One input view of one frame: the preprocessed input, the target crops and their cameras."""

    frame_id: int
    input_camera_name: str
    input_rgb: Tensor  # (H',W',3)
    input_mask: Tensor  # (H',W',1)
    input_camera: Cameras  # 1 view, scene frame, intrinsics A·K
    target_rgb: Tensor  # (V,R,R,3) background removed
    target_mask: Tensor  # (V,R,R,1)
    target_cameras: Cameras  # V views, scene frame, crop intrinsics
    target_names: List[str]
    placement: str


class CaptureEvalSet:
    """Items of a capture (module docstring); built once, indexable, ``len`` = number of items."""

    def __init__(self, root: str, cfg: CaptureEvalConfig, input_fraction: float, input_size: Sequence[int],
                 background: Any = "white", assets_root: Optional[str] = None) -> None:
        from ..capture.loader import CaptureSequence
        from ..utils.images import background_color

        self.cfg, self.root = cfg, Path(root)
        self.seq = CaptureSequence(root, cfg.cameras, cfg.frames)
        if len(self.seq) < 1:
            raise InputError(f"{root}: no complete frames to evaluate")
        if self.seq.num_cameras < 2:
            raise InputError(f"{root}: the real-data protocol needs >= 2 cameras, got {self.seq.num_cameras}")
        self.segmenter = self._segmenter(cfg.segmenter)
        if self.segmenter is None and not self.seq.has_masks:
            raise InputError(f"{root}: the capture has no masks; give real.segmenter={{name: <segmenter key>}}")
        self.bg = torch.tensor(background_color(background))
        self.input_fraction, self.input_size = float(input_fraction), tuple(int(x) for x in input_size)
        self.assets_root = assets_root
        self.items: List[CaptureItem] = []
        self.placements: Dict[int, Dict[str, Any]] = {}
        for i in range(len(self.seq)):
            self.items += self._frame_items(self.seq.frame(i))
            if cfg.max_items is not None and len(self.items) >= int(cfg.max_items):
                self.items = self.items[:int(cfg.max_items)]
                break

    @staticmethod
    def _segmenter(spec: Optional[Dict[str, Any]]):
        if not spec:
            return None
        from ..registry import build_from_cfg

        return build_from_cfg("segmenter", dict(spec))

    def _masks(self, images: Tensor, given: Optional[Tensor]) -> Tensor:
        if self.segmenter is None:
            return (given > 0.5).float()
        ims = (images.clamp(0, 1) * 255).round().to(torch.uint8).numpy()
        if getattr(self.segmenter, "needs_sequence", False):
            self.segmenter.fit(list(ims))
        return torch.from_numpy(np.stack([self.segmenter(im) for im in ims])).float()[..., None].gt(0.5).float()

    def _frame_items(self, frame: Dict[str, Any]) -> List[CaptureItem]:
        from .real_scene import scene_cameras

        cams_mm = self.seq.cameras
        masks = self._masks(frame["images"], frame["masks"])
        place = frame_placement(frame, cams_mm, masks, self.cfg.placement, self.cfg.canonical, self.assets_root)
        self.placements[int(frame["frame_id"])] = {k: (v.tolist() if isinstance(v, Tensor) else v)
                                                   for k, v in place.items()}
        cams = scene_cameras(cams_mm, place["centroid_mm"], place["rotation"], place["mm_to_unit"])
        images = frame["images"] * masks + self.bg.view(1, 1, 1, 3) * (1 - masks)  # background removed
        R = int(self.cfg.resolution)
        crops, crop_masks, A = preprocess_input(images, masks, fraction=self.cfg.crop_fraction, out_size=(R, R),
                                                background=self.bg)
        crop_cams = Cameras(transform_intrinsics(cams.K, A), cams.R, cams.t, R, R, None, list(cams.names),
                            cams.near, cams.far)
        rgb_in, m_in, A_in = preprocess_input(images, masks, fraction=self.input_fraction, out_size=self.input_size,
                                              background=self.bg)
        h, w = self.input_size
        items = []
        for k in range(len(cams)):
            if masks[k].sum() < 1:
                log.warning("frame %s: camera %s sees no mask; it is not used as an input", frame["frame_id"],
                            cams.names[k])
                continue
            others = [j for j in range(len(cams)) if j != k]
            in_cam = Cameras(transform_intrinsics(cams.K[k:k + 1], A_in[k:k + 1]), cams.R[k:k + 1], cams.t[k:k + 1],
                             w, h, None, [cams.names[k]], cams.near, cams.far)
            items.append(CaptureItem(int(frame["frame_id"]), cams.names[k], rgb_in[k], (m_in[k] > 0.5).float(),
                                     in_cam, crops[others], (crop_masks[others] > 0.5).float(), crop_cams[others],
                                     [cams.names[j] for j in others], place["mode"]))
        return items

    def __len__(self) -> int:
        return len(self.items)

    def __getitem__(self, i: int) -> CaptureItem:
        return self.items[i]

    def shuffled_partner(self, i: int) -> int:
        """Item whose input image replaces item i's in the shuffled control: the same camera of the
        frame half the set away when there are several frames, else the camera half the rig away."""
        frames = sorted({it.frame_id for it in self.items})
        it = self.items[i]
        if len(frames) > 1:
            f = frames[(frames.index(it.frame_id) + len(frames) // 2) % len(frames)]
            same = [j for j, o in enumerate(self.items) if o.frame_id == f and o.input_camera_name == it.input_camera_name]
            if same:
                return same[0]
        mine = [j for j, o in enumerate(self.items) if o.frame_id == it.frame_id]
        return mine[(mine.index(i) + len(mine) // 2) % len(mine)]


__all__ = ["CaptureEvalConfig", "CaptureEvalSet", "CaptureItem", "PLACEMENTS", "frame_placement",
           "triangulate_centre"]
