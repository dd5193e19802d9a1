"""Input-dependence diagnostics of a MoReMouse network on held-out dense-view scenes.

Does a checkpoint read its input image? Every evaluated scene is predicted three times: from its
real input, from a blank (background-colour) input with the same mask and camera, and from the
same view of a far-away held-out scene (the controls of :mod:`.controls`). From those predictions:

* :func:`input_dependence`: PSNR / mask IoU per input, the paired real − control differences with
  95% intervals over scenes, and the relative change of the triplanes;
* :func:`pose_variation`: whether predictions of different scenes differ as much as the scenes do;
* :func:`embedding_fidelity`: the predicted geodesic-embedding image inside the ground-truth mask;
* :func:`cross_attention_stats`: per decoder block, how much the cross-attention adds to the
  residual stream and how much of it changes with the input (forward hooks, model code untouched).

Everything runs without gradients, in eval mode (bin-midpoint ray samples): deterministic.
"""

from __future__ import annotations

import copy
import logging
import math
from dataclasses import dataclass, field
from itertools import combinations
from typing import Any, Dict, List, Mapping, Optional, Sequence

import torch
from torch import Tensor, nn

from ..cameras import Cameras
from ..data.dataset import DenseViewDataset, cameras_from_sample
from ..metrics import mask_iou, paired_difference, psnr
from ..metrics.embedding import masked_psnr
from ..data.targets import resize_targets
from .control_report import interval_better
from .controls import ControlInput, blank_input, shuffled_input

log = logging.getLogger(__name__)

#: the inputs every scene is predicted from: the real one first, then the controls
INPUTS = ("real", "blank", "shuffled")


@dataclass
class Prediction:
    """One prediction of a scene's target views: (V,H,W,3) rgb in [0,1], (V,H,W,1) opacity,
    (V,H,W,E) embedding or None."""

    rgb: Tensor
    opacity: Tensor
    embedding: Optional[Tensor]


@dataclass
class SceneResult:
    """Ground truth and the predictions of one evaluated scene.

    ``triplane_change``: ``{control: ||T_real − T_control|| / ||T_real||}``."""

    scene: int
    target_views: List[int]
    target: Dict[str, Tensor]  # rgb, mask, optionally embedding: (V,H,W,C)
    preds: Dict[str, Prediction] = field(default_factory=dict)
    triplane_change: Dict[str, float] = field(default_factory=dict)


def make_dataset(root, split: str, settings: Dict[str, Any]) -> DenseViewDataset:
    """The ``split`` of the dataset at ``root`` preprocessed like the run's inputs; deterministic
    views; every view but the input on the eval split, ``num_target_views`` on the train split."""
    targets = None if split == "eval" else int(settings["num_target_views"])
    return DenseViewDataset(str(root), split, num_target_views=targets, deterministic=True,
                            seed=int(settings["seed"]), input_fraction=float(settings["input_fraction"]),
                            input_size=settings["input_size"])


def evenly_spaced(total: int, n: Optional[int]) -> List[int]:
    """``n`` indices spread evenly over ``range(total)`` (first and last included); all when
    ``n`` is None or at least ``total``."""
    if total < 1:
        raise ValueError("evenly_spaced: no scenes to choose from")
    if n is None or n >= total:
        return list(range(total))
    if n < 1:
        raise ValueError(f"evenly_spaced: need at least one scene, got {n}")
    if n == 1:
        return [0]
    return sorted({round(i * (total - 1) / (n - 1)) for i in range(n)})


def real_input(sample: Mapping[str, Tensor]) -> ControlInput:
    """A sample's own preprocessed input with its preprocessed camera (A·K, R, t)."""
    return ControlInput(sample["input_rgb"], sample["input_mask"],
                        cameras_from_sample(sample, "input", preprocessed=True), int(sample["scene"]))


def scene_inputs(ds: DenseViewDataset, picked: DenseViewDataset, sample: Mapping[str, Tensor], i: int,
                 n: int) -> Dict[str, ControlInput]:
    """``{"real", "blank", "shuffled"}`` inputs of the ``i``-th of ``n`` evaluated scenes;
    ``picked`` lists the evaluated scenes (its ``indices``), so the shuffled partner is the
    evaluated scene ``(i + n // 2) % n`` seen from the same view index."""
    return {"real": real_input(sample), "blank": blank_input(sample, ds.background),
            "shuffled": shuffled_input(picked, sample, i, n)}


@torch.no_grad()
def predict(net: nn.Module, inp: ControlInput, cameras: Cameras):
    """(triplanes (1,3,C,H,W), :class:`Prediction`) of ``net`` for one input and V target cameras
    (world frame); world-frame networks ignore the input camera."""
    cam = inp.camera
    tri = net.encode(inp.rgb[None], cam.K, cam.t, cam.R)
    out = net.render_world(tri, cameras, cam.R)
    emb = out["embedding"][0].clamp(0, 1) if "embedding" in out else None
    return tri, Prediction(out["rgb"][0].clamp(0, 1), out["opacity"][0].clamp(0, 1), emb)


def _targets(sample: Mapping[str, Tensor], resolution: Optional[int]):
    """Target cameras and ground truth (rgb, mask, embedding) at ``resolution``² (None = stored)."""
    cams = cameras_from_sample(sample, "target")
    batch = {k: sample[k][None] for k in ("target_rgb", "target_mask", "target_embedding") if k in sample}
    target = {k: v[0] for k, v in resize_targets(batch, resolution).items()}
    if resolution is not None:
        cams = cams.resized(int(resolution), int(resolution))
    return cams, target


def collect_predictions(net: nn.Module, ds: DenseViewDataset, indices: Sequence[int],
                        resolution: Optional[int] = None, inputs: Sequence[str] = INPUTS) -> List[SceneResult]:
    """Predict every target view of the scenes ``ds[k]`` (k in ``indices``) from each of ``inputs``.

    Args:
        net: a :class:`~moremouse.models.MoReMouseNet` (put in eval mode here).
        ds: the eval split, ``num_target_views=None, deterministic=True``.
        indices: dataset indices of the evaluated scenes (e.g. :func:`evenly_spaced`).
        resolution: render and score at this square side (ground truth area-averaged), None = stored.
    Returns:
        one :class:`SceneResult` per scene, with ``preds[name]`` for every input name and the
        relative triplane change of every control.
    """
    net.eval()
    if len(indices) < 2:
        log.warning("diagnostics: %d evaluated scene(s): the shuffled control is the scene's own input", len(indices))
    picked = copy.copy(ds)
    picked.indices = [ds.indices[k] for k in indices]
    results = []
    for i, k in enumerate(indices):
        sample = ds[k]
        cams, target = _targets(sample, resolution)
        res = SceneResult(int(sample["scene"]), [int(v) for v in sample["target_views"]], target)
        controls = scene_inputs(ds, picked, sample, i, len(indices))
        tri_real = None
        for name in inputs:
            tri, res.preds[name] = predict(net, controls[name], cams)
            if name == "real":
                tri_real = tri
            elif tri_real is not None:
                res.triplane_change[name] = relative_change(tri_real, tri)
        results.append(res)
    return results


def relative_change(ref: Tensor, other: Tensor) -> float:
    """``||ref − other|| / ||ref||`` (Frobenius); 0 when both are zero."""
    num, den = float((ref - other).double().norm()), float(ref.double().norm())
    return num / den if den > 0 else (0.0 if num == 0 else math.inf)


def _finite_mean(values: Sequence[float]) -> Optional[float]:
    vals = [float(v) for v in values if v is not None and math.isfinite(float(v))]
    return sum(vals) / len(vals) if vals else None


def _stats(values: Sequence[float]) -> Dict[str, Optional[float]]:
    vals = [float(v) for v in values if math.isfinite(float(v))]
    if not vals:
        return {"mean": None, "min": None, "max": None}
    return {"mean": sum(vals) / len(vals), "min": min(vals), "max": max(vals)}


def view_metrics(results: Sequence[SceneResult], name: str) -> Dict[str, List[float]]:
    """Per target view (scenes in order) PSNR of rgb vs ground truth and mask IoU (opacity > 0.5
    vs target mask > 0.5) of the predictions from input ``name``."""
    out: Dict[str, List[float]] = {"psnr": [], "iou": []}
    for r in results:
        p = r.preds[name]
        out["psnr"] += psnr(p.rgb.float(), r.target["rgb"].float()).double().tolist()
        out["iou"] += mask_iou(p.opacity, r.target["mask"]).tolist()
    return out


def input_dependence(results: Sequence[SceneResult], controls: Sequence[str] = ("blank", "shuffled")
                     ) -> Dict[str, Any]:
    """Scores with the real input against each control input.

    Returns ``{"n_scenes", "n_views", "real": {psnr, iou}, <control>: {psnr, iou (control means),
    "real_minus_control": {psnr | iou: {mean_diff, ci95, wins, ties, n, n_groups} | None},
    "interval_above_zero": bool (some real − control interval lies entirely above zero: the
    project's input-blind criterion, which says nothing about the size of the gap),
    "triplane_rel_change": {mean, min, max}}}``. Intervals are 95% over the scenes' mean
    differences (the views of one scene share their input).
    """
    groups = [r.scene for r in results for _ in r.target_views]
    real = view_metrics(results, "real")
    out: Dict[str, Any] = {"n_scenes": len(results), "n_views": len(groups),
                           "real": {k: _finite_mean(v) for k, v in real.items()}}
    for c in controls:
        ctrl = view_metrics(results, c)
        diffs = {k: paired_difference(real[k], ctrl[k], True, groups) for k in ("psnr", "iou")}
        out[c] = {**{k: _finite_mean(v) for k, v in ctrl.items()}, "real_minus_control": diffs,
                  "interval_above_zero": any(interval_better(d) for d in diffs.values()),
                  "triplane_rel_change": _stats([r.triplane_change[c] for r in results if c in r.triplane_change])}
    return out


def pose_variation(results: Sequence[SceneResult], tolerance: float = 0.1) -> Dict[str, Any]:
    """Do predictions vary between scenes as much as the scenes do?

    For every pair of evaluated scenes and every target view index both have, the IoU between the
    two predicted masks (real inputs, opacity > 0.5) and between the two ground-truth masks. A
    model that ignores its input predicts one mask per camera (prediction IoU 1); the target is a
    prediction mean within ``tolerance`` of the ground truth's.

    Returns ``{"pred_iou_mean", "gt_iou_mean", "gap" (pred − gt), "within_tolerance", "tolerance",
    "n_scene_pairs", "n_view_pairs", "pred_empty_fraction"}`` (means None and ``within_tolerance``
    False without pairs). Two empty masks have IoU 1, so ``pred_empty_fraction`` (predicted masks
    with no pixel above 0.5) tells an all-empty model from one that draws one fixed mouse.
    """
    pred, gt, pairs = [], [], 0
    for a, b in combinations(results, 2):
        shared = sorted(set(a.target_views) & set(b.target_views))
        pairs += bool(shared)
        for v in shared:
            ia, ib = a.target_views.index(v), b.target_views.index(v)
            pred.append(float(mask_iou(a.preds["real"].opacity[ia][None], b.preds["real"].opacity[ib][None])))
            gt.append(float(mask_iou(a.target["mask"][ia][None], b.target["mask"][ib][None])))
    pm, gm = _finite_mean(pred), _finite_mean(gt)
    gap = None if pm is None or gm is None else pm - gm
    masks = [m for r in results for m in r.preds["real"].opacity]
    empty = sum(not bool((m > 0.5).any()) for m in masks) / max(len(masks), 1)
    return {"pred_iou_mean": pm, "gt_iou_mean": gm, "gap": gap,
            "within_tolerance": gap is not None and abs(gap) <= tolerance, "tolerance": tolerance,
            "n_scene_pairs": pairs, "n_view_pairs": len(pred), "pred_empty_fraction": empty}


def embedding_fidelity(results: Sequence[SceneResult], net: Optional[nn.Module] = None) -> Dict[str, Any]:
    """PSNR of the predicted embedding image inside the ground-truth mask, real vs blank input.

    Returns ``{"available": True, "real", "blank" (mean PSNR over views), "real_minus_blank":
    paired difference (95% interval over scenes)}``, or ``{"available": False, "reason"}`` when the
    model has no embedding channels or the data no embedding targets.
    """
    if net is not None and int(getattr(net, "embedding_channels", 0)) == 0:
        return {"available": False, "reason": "the model has no embedding channels"}
    if not results or "embedding" not in results[0].target or results[0].preds["real"].embedding is None:
        return {"available": False, "reason": "no embedding prediction or target"}
    vals: Dict[str, List[float]] = {"real": [], "blank": []}
    groups = []
    for r in results:
        for i in range(len(r.target_views)):
            groups.append(r.scene)
            for name in vals:
                pred, target = r.preds[name].embedding[i][None].double(), r.target["embedding"][i][None]
                vals[name].append(float(masked_psnr(pred, target, r.target["mask"][i][None])[0]))
    return {"available": True, "real": _finite_mean(vals["real"]), "blank": _finite_mean(vals["blank"]),
            "real_minus_blank": paired_difference(vals["real"], vals["blank"], True, groups)}
