"""A trained MoReMouse checkpoint on the six real views of markerless_mouse_1 frame 0 (a rearing
mouse), scored against the masks of the MAMMAL 6-view fit projected with the DANNCE calibration.

For each input view k: view k's tile is preprocessed as in training (:func:`preprocess_input`
with the fit mask), reconstructed, and rendered in all six cameras placed in the scene frame
(:mod:`moremouse.evaluation.real_scene`): ``input_view`` models get ``input_R`` = the input
camera's rotation and need only relative extrinsics (the DANNCE axes are kept); ``world`` models
get the cameras in the estimated canonical frame of the fit (``canonical``). Scores: mask IoU of
predicted opacity > 0.5 against the fit mask > 0.5 in the input camera and in the other five;
the same for a *blank* control (an all-background image with the real input's mask and camera);
the IoU between the reconstruction from view k and the blank one, and between reconstructions
from different views, each rendered in the same cameras.

Input pixels: :func:`preprocess_input` sets only the pixels that come from *outside* the source
image to the background, unless ``apply_mask``; without it the crop would show the real arena
around the mouse, whereas every training input is a render on white. ``mask_input`` (default)
composites the tile over the background with the fit mask first, so the tile's white "View k -
Original" label (top left, :data:`LABEL_BOX`, far from the mouse) becomes background too;
``label_in_crop`` records whether the label even falls inside the input window.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any, Dict, List, Optional, Sequence

import torch
from torch import Tensor

from ..cameras import Cameras
from ..errors import ConfigError
from ..data.preprocess import invert_points, preprocess_input, transform_intrinsics
from ..metrics import mask_iou
from .real_scene import CANONICAL, RealFrame, load_real_frame

#: (x0, y0, x1, y1) tile pixels holding the white "View k - Original" label (text ≈ x 5-115, y 5-20).
LABEL_BOX = (0, 0, 120, 24)


@dataclass
class RealFrameConfig:
    """Knobs of the real-frame evaluation (``real`` node of ``configs/eval_real.yaml``)."""

    input_fraction: Optional[float] = None  # None: the checkpoint run's data.sample.input_fraction, else 0.75
    input_size: Optional[Sequence[int]] = None  # [H, W]; None: the run's data.sample.input_size, else encoder's
    mask_input: bool = True  # composite the tile over the background with the fit mask (training inputs are on white)
    render_scale: float = 0.25  # renders and scored masks at this fraction of the 640x569 tiles
    canonical: str = "body_axis"  # world-frame models: heading (yaw only) or body_axis (yaw + pitch)
    device: str = "cpu"
    viewpoint: str = "estimate"  # estimate: also place the animal by the pose estimate (the main protocol) | given
    pose_estimator: Optional[str] = None  # a moremouse-train-pose checkpoint; None = the released one

    def __post_init__(self) -> None:
        if self.canonical not in CANONICAL:
            raise ConfigError(f"real.canonical must be one of {CANONICAL}, got {self.canonical!r}")
        if self.viewpoint not in ("estimate", "given"):
            raise ConfigError(f"real.viewpoint must be estimate or given, got {self.viewpoint!r}")
        if not 0 < float(self.render_scale) <= 2:
            raise ConfigError(f"real.render_scale must be in (0, 2], got {self.render_scale}")

    @classmethod
    def from_any(cls, cfg: Any) -> "RealFrameConfig":
        from ..utils.config import plain_dict

        d = plain_dict(cfg)
        known = {f.name for f in fields(cls)}
        if set(d) - known:
            raise ConfigError(f"real config: unknown keys {sorted(set(d) - known)}; known {sorted(known)}")
        return cls(**d)


def run_config(ckpt_path: Optional[str]) -> Any:
    """The training run's config beside ``RUN/checkpoints/*.ckpt`` (``RUN/config.yaml`` or
    ``RUN/.hydra/config.yaml``), or None."""
    from ..utils.files import read_yaml

    if not ckpt_path or Path(ckpt_path).parent.name != "checkpoints":
        return None
    run = Path(ckpt_path).parent.parent
    for cand in (run / "config.yaml", run / ".hydra" / "config.yaml"):
        if cand.is_file():
            return read_yaml(cand, "training run config")
    return None


def preprocess_settings(net: Any, cfg: RealFrameConfig, ckpt_path: Optional[str] = None) -> Dict[str, Any]:
    """input_fraction, input_size [H, W] and background RGB of the model input, each from the
    config, else the checkpoint run's data config, else 0.75 / the encoder's image size / white."""
    from omegaconf import OmegaConf

    from ..utils.images import background_color

    run = run_config(ckpt_path)

    def pick(key: str) -> Any:
        return None if run is None else OmegaConf.select(run, key, default=None, throw_on_resolution_failure=False)

    res = pick("data.generation.resolution")
    run_size = pick("data.sample.input_size") or ([res, res] if res else None)
    enc = int(getattr(net.encoder, "image_size", None) or 64)
    choices = {"input_fraction": (cfg.input_fraction, pick("data.sample.input_fraction"), 0.75),
               "input_size": (cfg.input_size, run_size, [enc, enc]),
               "background": (None, pick("data.generation.source.background"), "white")}
    out: Dict[str, Any] = {"sources": {}}
    for key, (given, from_run, default) in choices.items():
        value, src = next((v, s) for v, s in ((given, "config"), (from_run, "run config"), (default, "default"))
                          if v is not None)
        out[key], out["sources"][key] = value, src
    out["input_fraction"] = float(out["input_fraction"])
    out["input_size"] = [int(x) for x in out["input_size"]]
    out["background"] = list(background_color(out["background"]))
    return out


def label_in_crop(A: Tensor, size: Sequence[int], box: Sequence[int] = LABEL_BOX) -> bool:
    """Whether any of the label box's source pixels lands inside the preprocessed input window."""
    h, w = size
    corners = torch.tensor([[0.0, 0.0], [w, 0.0], [0.0, h], [w, h]])
    src = invert_points(corners, A)  # the window in tile pixels (a similarity: an axis-aligned box)
    lo, hi = src.min(0).values, src.max(0).values
    return bool(lo[0] < box[2] and hi[0] > box[0] and lo[1] < box[3] and hi[1] > box[1])


def model_input(frame: RealFrame, k: int, settings: Dict[str, Any], mask_input: bool, blank: bool = False):
    """(rgb (H',W',3), mask (H',W',1), input camera (pose + A·K), A) of view k, or of its blank control."""
    bg = torch.tensor(settings["background"])
    image = bg.expand_as(frame.images[k]) if blank else frame.images[k]
    rgb, mask, A = preprocess_input(image, frame.masks[k], fraction=settings["input_fraction"],
                                    out_size=tuple(settings["input_size"]), background=bg, apply_mask=mask_input)
    c = frame.cameras
    h, w = settings["input_size"]
    cam = Cameras(transform_intrinsics(c.K[k:k + 1], A), c.R[k:k + 1], c.t[k:k + 1], w, h, None, [c.names[k]],
                  c.near, c.far)
    return rgb, mask, cam, A


def _ious(pred: Tensor, fit: Tensor, k: int, names: Sequence[str]) -> Dict[str, Any]:
    """IoU in the input camera k and in the other cameras (names, values, mean); predicted mask
    area (fraction of the image with opacity > 0.5) in every camera."""
    iou = mask_iou(pred, fit).tolist()
    others = [i for i in range(len(iou)) if i != k]
    vals = [iou[i] for i in others]
    return {"iou_input_cam": iou[k],
            "iou_other_cams": {"cameras": [names[i] for i in others], "values": vals, "mean": sum(vals) / len(vals)},
            "pred_mask_area": (pred[..., 0] > 0.5).float().mean((1, 2)).tolist()}


def _mean_iou(a: Tensor, b: Tensor) -> float:
    return float(mask_iou(a, b).mean())


def evaluate_real_frame(method: Any, frame: RealFrame, settings: Dict[str, Any], cfg: RealFrameConfig) -> Dict[str, Any]:
    """Run ``method`` (a :class:`ReconstructionMethod`) from each input view and its blank control.

    Returns ``{"views": [per input view], "cross_view_iou": 6x6, "summary": ..., "visuals": ...}``
    (``visuals``: tensors for the figure, dropped from the JSON)."""
    w = max(8, round(frame.cameras.width * cfg.render_scale))
    h = max(8, round(frame.cameras.height * cfg.render_scale))
    cams = frame.cameras.resized(w, h)
    fit = frame.fit_masks(w, h)
    n = len(cams)
    views, masks, vis = [], [], {"inputs": [], "renders": [], "blank_renders": [], "fit": fit,
                                 "tiles": frame.images, "render_size": (h, w)}
    t0 = time.perf_counter()
    for k in range(n):
        rgb, m, in_cam, A = model_input(frame, k, settings, cfg.mask_input)
        pred = method.predict(rgb, m, cams, input_camera=in_cam)
        b_rgb, b_m, b_cam, _ = model_input(frame, k, settings, cfg.mask_input, blank=True)
        blank = method.predict(b_rgb, b_m, cams, input_camera=b_cam)
        row = {"input_view": k, "camera": cams.names[k], **_ious(pred["mask"], fit, k, cams.names),
               "blank": _ious(blank["mask"], fit, k, cams.names),
               "iou_vs_blank": _mean_iou(pred["mask"], blank["mask"]),
               "label_in_crop": label_in_crop(A, settings["input_size"])}
        views.append(row)
        masks.append(pred["mask"])
        vis["inputs"].append(rgb)
        vis["renders"].append(pred["rgb"])
        vis["blank_renders"].append(blank["rgb"][k])
    cross = [[_mean_iou(masks[i], masks[j]) for j in range(n)] for i in range(n)]
    return {"cameras": list(cams.names), "render_size": [h, w], "fit_mask_area": fit.mean((1, 2, 3)).tolist(),
            "views": views, "cross_view_iou": cross, "summary": summarize(views, cross),
            "seconds": time.perf_counter() - t0, "visuals": vis}


def summarize(views: List[Dict[str, Any]], cross: List[List[float]]) -> Dict[str, float]:
    """Means over the input views; ``cross_view_iou_mean`` over the off-diagonal pairs."""
    def mean(xs):
        xs = list(xs)
        return sum(xs) / len(xs)

    n = len(cross)
    return {"iou_input_cam": mean(v["iou_input_cam"] for v in views),
            "iou_other_cams": mean(v["iou_other_cams"]["mean"] for v in views),
            "blank_iou_input_cam": mean(v["blank"]["iou_input_cam"] for v in views),
            "blank_iou_other_cams": mean(v["blank"]["iou_other_cams"]["mean"] for v in views),
            "iou_vs_blank": mean(v["iou_vs_blank"] for v in views),
            "cross_view_iou_mean": mean(cross[i][j] for i in range(n) for j in range(n) if i != j)}


def load_checkpoint_network(ckpt_path: Optional[str]) -> Any:
    """MoReMouseNet from a training checkpoint; a bad file gives one line (InputError / CheckpointError)."""
    from ..baselines.moremouse_method import load_network
    from ..errors import ConfigError, InputNotFoundError

    if not ckpt_path:
        raise ConfigError("give ckpt_path=PATH (a moremouse-train checkpoint, e.g. RUN/checkpoints/last.ckpt)")
    if not Path(ckpt_path).is_file():
        raise InputNotFoundError(f"checkpoint not found: {ckpt_path}")
    return load_network(str(ckpt_path))  # corrupt / foreign / mismatching files: one CheckpointError line


def run_real_frame(ckpt_path: str, out: Path, cfg: RealFrameConfig, assets_root: Optional[str] = None,
                   net: Any = None) -> Dict[str, Any]:
    """Load the checkpoint (or take ``net``) and the assets, evaluate, write
    ``real_frame.{json,md,png}`` into ``out``; returns the results (without visuals, with ``outputs``)."""
    from ..baselines.moremouse_method import MoReMouseMethod
    from .real_frame_report import write_real_frame
    from .real_scene import refuse_inside_assets

    net = net if net is not None else load_checkpoint_network(ckpt_path)
    frame_kind = getattr(net, "frame", "world")
    frame = load_real_frame(assets_root, cfg.canonical if frame_kind == "world" else None)
    refuse_inside_assets(out, assets_root)
    settings = preprocess_settings(net, cfg, ckpt_path)
    method = MoReMouseMethod(net=net, device=cfg.device)
    with torch.no_grad():
        res = evaluate_real_frame(method, frame, settings, cfg)
        if cfg.viewpoint == "estimate" and frame_kind == "world":
            from ..baselines.moremouse_method import load_estimator
            from .real_frame_pose import evaluate_estimated_placement, fit_keypoints_mm

            res["estimated_placement"] = evaluate_estimated_placement(
                method, load_estimator(cfg.pose_estimator), frame, settings, cfg.render_scale, cfg.mask_input,
                fit_keypoints_mm(assets_root), oracle=res)
    res = {"checkpoint": str(ckpt_path) if ckpt_path else None, "model_frame": frame_kind,
           "input_camera": getattr(net, "input_camera", "none"), "preprocess": {**settings, "mask_input": cfg.mask_input},
           "placement": frame.placement, **res}
    paths = write_real_frame(res, Path(out))
    res.pop("visuals")
    res["outputs"] = {k: str(v) for k, v in paths.items()}
    return res
