"""Render banks for the pose estimator: preprocessed inputs with their viewpoint, pose and keypoints.

A bank holds ``views_per_frame`` renders of each chosen pose-sequence frame from directions drawn
uniformly on the dense-view sphere (roll 0: world z up in the image, as the dense-view rigs),
preprocessed exactly like the network's inputs (:func:`moremouse.data.preprocess.preprocess_input`),
plus, per frame, θ and bone lengths (Ψ_l) and the 22 keypoints in the canonical scene frame (the
frame's vertices centred as the scene source centres them, scene units). Banks are deterministic
in their settings and cached as plain ``.npz`` (no pickles) under ``cache_dir("pose_bank")``.

Training banks use every frame of the pose sequence's *training* third (the dense-view dataset
uses an even subset of the same third), never an evaluation frame.
"""

from __future__ import annotations

import logging
from dataclasses import asdict, dataclass
from typing import Any, Dict, Optional, Sequence

import numpy as np
import torch
from torch import Tensor

from ..cameras import Cameras
from ..cameras.rigs import intrinsics_from_fov, look_at
from ..data.plan import config_hash, even_subset, split_frames
from ..data.preprocess import preprocess_input
from ..errors import ConfigError, InputError
from ..utils.paths import atomic_path, cache_dir

log = logging.getLogger(__name__)
BANK_FORMAT = "moremouse-pose-bank/1"


@dataclass
class BankSpec:
    """What a bank renders. ``split``: ``train`` (first third of the sequence) or ``eval`` (last
    third); ``max_frames``: an even subset of the split's frames (None = all); ``views_per_frame``:
    uniform random sphere directions per frame; ``render_size``: the render before preprocessing;
    ``input_size`` / ``input_fraction``: the network-input preprocessing; ``seed``: the directions;
    ``views``: names of fixed evaluation directions (``front``, ``back``, ``left``, ``right``, as the
    dense-view eval rig) instead of random ones (``views_per_frame`` is then their number)."""

    split: str = "train"
    max_frames: Optional[int] = None
    views_per_frame: int = 16
    render_size: int = 128
    input_size: int = 64
    input_fraction: float = 0.75
    seed: int = 0
    views: Optional[Sequence[str]] = None

    def __post_init__(self) -> None:
        from ..cameras.rigs import EVAL_VIEW_DIRECTIONS

        if self.views is not None:
            self.views = [str(v) for v in self.views]
            bad = [v for v in self.views if v not in EVAL_VIEW_DIRECTIONS]
            if bad or not self.views:
                raise ConfigError(f"pose bank views must be some of {', '.join(EVAL_VIEW_DIRECTIONS)}, got {self.views}")
            self.views_per_frame = len(self.views)
        if self.split not in ("train", "eval"):
            raise ConfigError(f"pose bank split must be train or eval, got {self.split!r}")
        if self.views_per_frame < 1 or self.render_size < 8 or self.input_size < 8:
            raise ConfigError("pose bank: views_per_frame >= 1, render_size and input_size >= 8")


def scene_keypoints(source: Any, frame: int) -> Tensor:
    """(22,3) keypoints of ``frame`` in the canonical scene frame (centred like its vertices)."""
    from ..data.sources import centre_vertices

    params = source.poses[int(frame)].local().to(source.background.device)
    with torch.no_grad():
        out = source.body(params)
    verts, kp = out.vertices[0], out.keypoints[0]
    if kp.shape[0] == 0:
        raise ConfigError(f"the body model {type(source.body).__name__} has no keypoint regressor")
    centre = verts - centre_vertices(verts, source.center)     # the offset the source subtracts
    return ((kp - centre[:1]) * source.mm_to_unit).cpu()


def uniform_directions(n: int, generator: torch.Generator) -> Tensor:
    """(n,3) directions uniform on the sphere."""
    d = torch.randn(n, 3, generator=generator, dtype=torch.float64)
    return (d / d.norm(dim=-1, keepdim=True)).float()


def fixed_directions(names: Sequence[str]) -> Tensor:
    """(V,3) unit directions of named evaluation views."""
    from ..cameras.rigs import EVAL_VIEW_DIRECTIONS

    return torch.tensor([EVAL_VIEW_DIRECTIONS[n] for n in names], dtype=torch.float32)


def render_inputs(source: Any, frame: int, directions: Tensor, radius: float, fov_deg: float,
                  render_size: int, input_size: int, fraction: float) -> Dict[str, Tensor]:
    """``rgb`` (V,S,S,3), ``mask`` (V,S,S,1) preprocessed inputs of ``frame`` seen from ``directions``
    (V,3), S = ``input_size``, their world-to-camera ``R`` (V,3,3) and the preprocessed intrinsics
    ``K_pre`` (V,3,3) = A·K (the cameras' t is (0, 0, radius))."""
    R, t = look_at(radius * directions)
    K = intrinsics_from_fov(fov_deg, render_size, render_size, len(directions))
    cams = Cameras(K, R, t, render_size, render_size, None, [f"v{i}" for i in range(len(directions))],
                   near=max(radius - 1.5, 1e-3), far=radius + 1.5)
    out = source.render_scene(int(frame), cams)
    bg = source.background.detach().cpu()
    img, m, A = preprocess_input(out["rgb"], out["mask"], fraction=fraction, out_size=(input_size, input_size),
                                 background=bg)
    return {"rgb": img, "mask": m, "R": R, "K_pre": A @ K}


def build_bank(source: Any, generation: Dict[str, Any], spec: BankSpec, progress: bool = True) -> Dict[str, np.ndarray]:
    """Render the bank ``spec`` of the dataset described by ``generation`` from ``source``."""
    from tqdm import tqdm

    frames = even_subset(split_frames(int(generation["num_frames"]), spec.split), spec.max_frames)
    g = torch.Generator().manual_seed(int(spec.seed))
    S, V = spec.input_size, spec.views_per_frame
    rgb = np.zeros((len(frames) * V, S, S, 3), np.uint8)
    mask = np.zeros((len(frames) * V, S, S), np.uint8)
    dirs = np.zeros((len(frames) * V, 3), np.float32)
    K_pre = np.zeros((len(frames) * V, 3, 3), np.float32)
    kps, thetas, bones = [], [], []
    for i, f in enumerate(tqdm(frames, desc=f"pose bank ({spec.split})", disable=not progress, leave=False)):
        d = uniform_directions(V, g) if spec.views is None else fixed_directions(spec.views)
        r = render_inputs(source, f, d, float(generation["radius"]), float(generation["fov_deg"]),
                          spec.render_size, S, spec.input_fraction)
        sl = slice(i * V, (i + 1) * V)
        rgb[sl] = (r["rgb"].clamp(0, 1) * 255).round().byte().numpy()
        mask[sl] = (r["mask"][..., 0].clamp(0, 1) * 255).round().byte().numpy()
        dirs[sl] = d.numpy()
        K_pre[sl] = r["K_pre"].numpy()
        kps.append(scene_keypoints(source, f).numpy())
        p = source.poses[int(f)]
        thetas.append(p.theta[0].detach().cpu().numpy())
        bones.append(p.bone_lengths[0].detach().cpu().numpy())
    return {"rgb": rgb, "mask": mask, "direction": dirs, "K_pre": K_pre, "view_frame": np.repeat(np.arange(len(frames)), V),
            "frames": np.asarray(frames, np.int64), "keypoints": np.stack(kps).astype(np.float32),
            "theta": np.stack(thetas).astype(np.float32), "bone_lengths": np.stack(bones).astype(np.float32)}


def bank_key(generation: Dict[str, Any], body: Dict[str, Any], pose_prior: Dict[str, Any], spec: BankSpec) -> str:
    return config_hash(BANK_FORMAT, generation, body, pose_prior, asdict(spec))


BANK_KEYS = ("rgb", "mask", "direction", "K_pre", "view_frame", "frames", "keypoints", "theta", "bone_lengths")


def load_or_build_bank(generation: Dict[str, Any], body: Dict[str, Any], pose_prior: Dict[str, Any], spec: BankSpec,
                       source: Any = None, progress: bool = True, cameras: bool = False) -> Dict[str, np.ndarray]:
    """The cached bank of these settings, rendering (and caching) it when absent or incomplete
    (``cameras``: the preprocessed intrinsics ``K_pre`` are needed too)."""
    path = cache_dir("pose_bank") / f"bank-{bank_key(generation, body, pose_prior, spec)}.npz"
    if path.is_file():
        try:
            with np.load(path, allow_pickle=False) as z:
                bank = {k: z[k] for k in z.files}
        except (OSError, ValueError) as exc:
            raise InputError(f"pose bank cache {path} is unreadable ({exc}); delete it to re-render") from None
        if all(k in bank for k in BANK_KEYS if k != "K_pre" or cameras):
            return bank
    if source is None:
        from ..data.generate import build_source

        source = build_source(generation, body, pose_prior, "cpu")
    bank = build_bank(source, generation, spec, progress)
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:
            np.savez(fh, **bank)
    log.info("pose bank: %d inputs of %d frames cached in %s", len(bank["rgb"]), len(bank["frames"]), path)
    return bank


__all__ = ["BankSpec", "BANK_FORMAT", "build_bank", "load_or_build_bank", "render_inputs", "scene_keypoints",
           "uniform_directions"]
