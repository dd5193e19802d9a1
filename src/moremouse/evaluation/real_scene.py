"""The real markerless_mouse_1 frame 0 placed in the dense-view scene frame.

The *scene frame* is the dense-view data's: DANNCE world (mm, z up, floor at z = 0) translated to
the fit's vertex centroid (``data.generation.source.center: centroid``) and scaled by 1/180
(``PAPER_MM_TO_UNIT``), optionally rotated by ``M`` into the body model's canonical frame (head
towards -y, z up, +x = the animal's left; :mod:`moremouse.body.procedural_skeleton`, MAMMAL's
FORMAT.md), which ``world``-frame models reconstruct in, since the dense-view scenes drop the
global pose (``MeshBodySource`` renders ``PoseParams.local()``). Masks are *fit-derived*: the
MAMMAL 6-view fit rendered with the mesh renderer through the DANNCE calibration.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Dict, Optional, Sequence, Tuple

import numpy as np
import torch
from torch import Tensor

from ..errors import ConfigError, InputError, InputNotFoundError, RunDirError
from ..cameras import PAPER_MM_TO_UNIT, Cameras
from ..capture.real import FRAME0, MOUSE1, frame0_cameras, load_frame0_fit, load_frame0_tiles, render_fit_masks
from ..utils.paths import ASSETS_ENV, assets_dir

#: DANNCE world up: the floor is z = 0 (the fit's lowest vertex is at z = -0.03 mm), all cameras above it.
DANNCE_UP = (0.0, 0.0, 1.0)
CANONICAL = ("heading", "body_axis")
REQUIRED = (f"{MOUSE1}/cameras.json", f"{FRAME0}/mammal_fits_world_mm/mouse_frame0.obj",
            *(f"{FRAME0}/frame0_6views_640x569/view{k}_orig.png" for k in range(6)))


def resolve_assets(assets_root: Optional[str] = None) -> Path:
    """The asset folder holding ``real/markerless_mouse_1``; one clear error when anything is missing."""
    root = Path(assets_root) if assets_root else assets_dir()
    if root is None:
        raise InputNotFoundError(f"real assets not found: looked in ${ASSETS_ENV} (unset or not a folder) and for "
                                 f"shared/assets above {Path.cwd()} and above the source tree (../shared/assets)")
    if not root.is_dir():
        raise InputNotFoundError(f"real assets not found: {root} (assets_dir, default ${ASSETS_ENV}) is not a folder; "
                                 "point it at the folder holding real/ and mammal_mouse/ (../shared/assets)")
    missing = [r for r in REQUIRED if not (root / r).exists()]
    if missing:
        raise InputNotFoundError(f"real frame-0 assets missing under {root}: {', '.join(missing)} "
                                 f"(set ${ASSETS_ENV} to the folder holding real/ and mammal_mouse/)")
    return root


def refuse_inside_assets(out: Path, assets_root: Optional[str] = None) -> None:
    """ValueError when ``out`` lies inside the asset folder (outputs never go beside an asset)."""
    root = resolve_assets(assets_root).resolve()
    out_r = Path(out).resolve()
    if root == out_r or root in out_r.parents:
        raise RunDirError(f"refusing to write outputs into {out} inside the asset folder {root}")


def mammal_parts(num_vertices: int, assets_root: Path) -> Tuple[np.ndarray, np.ndarray]:
    """(tail, head) vertex masks of the MAMMAL topology (skinning weight > 0.5 on the tail joints,
    resp. skull / snout / jaw / ears): the fit OBJ has exactly the model's vertex order."""
    from ..body.mammal import mammal_joint_groups
    from ..body.mammal_io import load_mammal_dir

    root = Path(assets_root) / "mammal_mouse"
    if not (root / "mouse_txt").is_dir():
        raise InputNotFoundError(f"MAMMAL model not found at {root} (needed to orient the fit for a world-frame model)")
    d = load_mammal_dir(root)
    if len(d["vertices"]) != num_vertices:
        raise InputError(f"the fit has {num_vertices} vertices, the MAMMAL model {len(d['vertices'])}: not its topology")
    W, g = d["weights"], mammal_joint_groups(d["joint_names"])
    return W[:, g["tail"]].sum(1) > 0.5, W[:, g["head"] + g["snout"] + g["jaw"] + g["ears"]].sum(1) > 0.5


def _principal(x: np.ndarray) -> Tuple[np.ndarray, float]:
    """Unit direction of largest variance of centred points (N,3) and the ratio of the two
    largest standard deviations (how well it is defined)."""
    w, U = np.linalg.eigh(np.cov(x.T))
    return U[:, -1], float(math.sqrt(w[-1] / max(w[-2], 1e-12)))


def _unit(v: np.ndarray) -> np.ndarray:
    return v / max(float(np.linalg.norm(v)), 1e-12)


def canonical_rotation(vertices: np.ndarray, tail: np.ndarray, head: np.ndarray, mode: str = "body_axis",
                       up: Sequence[float] = DANNCE_UP) -> Tuple[np.ndarray, Dict[str, Any]]:
    """Estimate ``M`` (3,3), X_canonical = M · (X - centroid), of a mouse mesh (tail excluded).

    Heading h: the principal axis of the body vertices projected on the floor plane, signed
    towards the head vertices (a principal axis has no sign). ``heading``: yaw only, rows
    (left = up × h, -h, up): a rearing mouse stays upright in the canonical frame. ``body_axis``:
    also the pitch, the 3D principal axis a of the body (signed to the head) becomes -y and the
    left axis is kept horizontal (no roll): this un-rears the mouse, as the dense-view data do (the
    pose prior puts the rearing pitch, up to ~0.85 rad, in the global rotation, which the scenes
    drop, and bends the tail base up to keep the tail on the floor).

    Ambiguities: a principal axis has no sign (the head vertices give it; the silhouettes barely
    do, the body is nearly symmetric end to end); how much of a rear is global pitch and how much
    spine bend is a convention (``body_axis`` puts all of it in the pitch); the tail, excluded
    here, and the body's curvature make the axis a least-squares estimate (on frame 0 it is ~15°
    from a Procrustes fit of the MAMMAL rest mesh to the fit).
    """
    upv = _unit(np.asarray(up, dtype=np.float64))
    body = vertices[~tail].astype(np.float64)
    d = body - body.mean(0)
    to_head = vertices[head].astype(np.float64).mean(0) - body.mean(0)
    h, floor_ratio = _principal(d - np.outer(d @ upv, upv))
    h = _unit(h - (h @ upv) * upv)
    h = h if h @ to_head >= 0 else -h
    a, axis_ratio = _principal(d)
    a = a if a @ to_head >= 0 else -a
    left = _unit(np.cross(upv, h))
    if mode == "heading":
        M = np.stack([left, -h, upv])
    elif mode == "body_axis":  # no roll: the left axis is horizontal (⟂ up and a; the floor one if a is ~vertical)
        left = _unit(np.cross(upv, a)) if np.linalg.norm(np.cross(upv, a)) > 0.05 else _unit(left - (left @ a) * a)
        M = np.stack([left, -a, np.cross(a, left)])
    else:
        raise ConfigError(f"canonical must be one of {CANONICAL}, got {mode!r}")
    info = {"mode": mode, "heading_deg": math.degrees(math.atan2(h[1], h[0])),
            "body_pitch_deg": math.degrees(math.asin(float(np.clip(a @ upv, -1, 1)))),
            "floor_axis_sd_ratio": floor_ratio, "body_axis_sd_ratio": axis_ratio,
            "head_offset_mm": float(np.linalg.norm(to_head)), "up": upv.tolist()}
    return M, info


def scene_cameras(cams: Cameras, centroid_mm: Tensor, M: Optional[Tensor] = None,
                  mm_to_unit: float = PAPER_MM_TO_UNIT) -> Cameras:
    """Cameras of DANNCE world mm seen in the scene frame X_s = M (X - c) · mm_to_unit:
    R_s = R Mᵀ, t_s = (R c + t) · mm_to_unit (images unchanged)."""
    c = centroid_mm.to(cams.R)
    t = (torch.einsum("nij,j->ni", cams.R, c) + cams.t) * mm_to_unit
    out = Cameras(cams.K, cams.R, t, cams.width, cams.height, cams.dist, list(cams.names),
                  cams.near * mm_to_unit, cams.far * mm_to_unit)
    return out if M is None else out.rotate_world(M.to(cams.R))


def scene_points(X_mm: Tensor, centroid_mm: Tensor, M: Optional[Tensor] = None,
                 mm_to_unit: float = PAPER_MM_TO_UNIT) -> Tensor:
    """(P,3) DANNCE mm -> scene frame, the transform of :func:`scene_cameras`."""
    X = (X_mm - centroid_mm.to(X_mm)) * mm_to_unit
    return X if M is None else X @ M.to(X).T


@dataclass
class RealFrame:
    """Frame 0: tiles (6,H,W,3) in [0,1], fit masks (6,H,W,1) at the tile size, cameras in DANNCE mm
    and in the scene frame, fit vertices (mm and scene), faces, and the frame's placement."""

    images: Tensor
    masks: Tensor
    cameras_mm: Cameras
    cameras: Cameras
    vertices_mm: Tensor
    vertices: Tensor
    faces: Tensor
    rotation: Tensor
    placement: Dict[str, Any]

    def fit_masks(self, width: int, height: int) -> Tensor:
        """(6,h,w,1) projected fit masks for cameras resized to w x h (DANNCE frame, mm)."""
        return render_fit_masks(self.vertices_mm, self.faces, self.cameras_mm.resized(width, height))


def load_real_frame(assets_root: Optional[str] = None, canonical: Optional[str] = "body_axis") -> RealFrame:
    """Read frame 0 and place it; ``canonical`` None keeps the DANNCE axes (enough for input_view models)."""
    root = resolve_assets(assets_root)
    cams_mm = frame0_cameras(root)
    mesh = load_frame0_fit(root)
    v_mm = torch.from_numpy(mesh["vertices"]).float()
    faces = torch.from_numpy(mesh["faces"]).long()
    centroid = v_mm.mean(0)
    placement: Dict[str, Any] = {"centroid_mm": centroid.tolist(), "mm_to_unit": PAPER_MM_TO_UNIT}
    M = torch.eye(3)
    if canonical is None:
        placement["canonical"] = {"mode": "none: DANNCE world axes (an input_view model needs relative extrinsics only)"}
    else:
        tail, head = mammal_parts(len(v_mm), root)
        M_np, info = canonical_rotation(mesh["vertices"], tail, head, canonical)
        M = torch.as_tensor(M_np, dtype=torch.float32)
        placement["canonical"] = {**info, "rotation": M_np.tolist()}
    images = torch.from_numpy(load_frame0_tiles(root, len(cams_mm))).float() / 255.0
    masks = render_fit_masks(v_mm, faces, cams_mm)
    return RealFrame(images, masks, cams_mm, scene_cameras(cams_mm, centroid, M), v_mm,
                     scene_points(v_mm, centroid, M), faces, M, placement)
