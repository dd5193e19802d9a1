"""Held-out scores of viewpoint and pose estimates: the estimator against retrieval and silhouette_fit.

Inputs are renders of the evaluation frames (the last third of the pose sequence, never seen in
training) preprocessed as the network's inputs. For every method:

* viewpoint: the geodesic angle (deg) between the estimated and the true world-to-camera rotation
  (median, share within 15° and 30°);
* keypoints: MPJPE (mm) in the input camera's frame, both sets centred at the body centroid (the
  scene origin), so heading errors count ("raw"), and after a per-sample similarity Procrustes
  alignment ("PA"), overall and per MOUSE22 group.

Paired differences against each reference are mean ± 1.96·s/√k over frames (the views of a frame
share its pose), :func:`moremouse.metrics.paired.paired_difference`.
"""

from __future__ import annotations

from typing import Any, Dict, Mapping

import time
from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor

from ..metrics.keypoints import KEYPOINT_GROUPS, group_means, joint_errors
from ..metrics.paired import paired_difference
from ..pose.bank import BankSpec, load_or_build_bank
from ..pose.references import BankRetrieval
from ..pose.train import bank_tensors, score
from ..pose.viewpoint import angle_between


def camera_keypoints(R: Tensor, keypoints: Tensor) -> Tensor:
    """(N,22,3) keypoints (canonical, centred) in the camera's rotated frame: R · X."""
    return torch.einsum("nij,nkj->nki", R.double(), keypoints.double())


def method_scores(R_pred: Tensor, kp_pred: Tensor, R_true: Tensor, kp_true: Tensor, mm_per_unit: float) -> Dict[str, Any]:
    """Per-view arrays: ``angle`` (N,), ``raw``/``pa`` {group: (N,)} in mm."""
    ang = angle_between(R_pred.double(), R_true.double()).numpy()
    P = camera_keypoints(R_pred, kp_pred).numpy() * mm_per_unit
    G = camera_keypoints(R_true, kp_true).numpy() * mm_per_unit
    return {"angle": ang, "raw": group_means(joint_errors(P, G)), "pa": group_means(joint_errors(P, G, aligned=True))}


def summarise(scores: Mapping[str, Any]) -> Dict[str, Any]:
    a = np.asarray(scores["angle"])
    out = {"n": int(len(a)), "median_angle_deg": float(np.median(a)), "within_15": float((a <= 15).mean()),
           "within_30": float((a <= 30).mean())}
    for kind in ("raw", "pa"):
        out[f"mpjpe_{kind}_mm"] = {g: float(np.nanmean(v)) for g, v in scores[kind].items()}
    return out


def compare(main: Mapping[str, Any], other: Mapping[str, Any], frames: np.ndarray) -> Dict[str, Any]:
    """main − other, paired over views with frame groups: angle and MPJPE (raw, PA, all keypoints)."""
    return {"angle": paired_difference(main["angle"], other["angle"], higher_is_better=False, groups=list(frames)),
            "mpjpe_raw": paired_difference(main["raw"]["all"], other["raw"]["all"], higher_is_better=False,
                                           groups=list(frames)),
            "mpjpe_pa": paired_difference(main["pa"]["all"], other["pa"]["all"], higher_is_better=False,
                                          groups=list(frames))}


def markdown(summary: Mapping[str, Mapping[str, Any]]) -> str:
    """The per-method table (viewpoint and MPJPE per group)."""
    groups = ["all", *KEYPOINT_GROUPS]
    head = ("| method | n | median angle (°) | ≤15° | ≤30° | " + " | ".join(f"raw {g}" for g in groups) + " | "
            + " | ".join(f"PA {g}" for g in groups) + " |")
    lines = [head, "|" + "---|" * (5 + 2 * len(groups))]
    for name, s in summary.items():
        cells = [name, str(s["n"]), f"{s['median_angle_deg']:.1f}", f"{100 * s['within_15']:.0f}%",
                 f"{100 * s['within_30']:.0f}%"]
        cells += [f"{s['mpjpe_raw_mm'][g]:.1f}" for g in groups] + [f"{s['mpjpe_pa_mm'][g]:.1f}" for g in groups]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


@dataclass
class PoseEvalConfig:
    """``eval`` node: ``max_frames`` held-out frames seen from the 4 evaluation views (``front``,
    ``back``, ``left``, ``right``) and from ``sphere_views`` random sphere directions each;
    ``silhouette_fit_every``: the silhouette-fit reference on every k-th of those frames (its fit
    costs seconds per input; 0 = skip it)."""

    max_frames: int = 48
    sphere_views: int = 4
    silhouette_fit_every: int = 4
    seed: int = 1


def silhouette_fit_estimates(generation: Dict[str, Any], body_cfg: Dict[str, Any], bank: Dict[str, np.ndarray],
                             rows: np.ndarray, body: Any, center: str, mm_to_unit: float) -> Dict[str, torch.Tensor]:
    """Viewpoint and keypoints of the ``silhouette_fit`` baseline on bank ``rows``: the template fitted
    to the input mask in the *true* input camera (it needs that camera); its rotation composed with
    the camera's gives its viewpoint estimate, its θ and scale its keypoints."""
    from ..baselines.silhouette_fit import SilhouetteFitBaseline
    from ..cameras import Cameras
    from ..pose.estimator import posed_body

    fit = SilhouetteFitBaseline(body=body_cfg, source=generation.get("source"))
    t = bank_tensors(bank)
    S = bank["rgb"].shape[1]
    Rs, kps = [], []
    for i in rows:
        cam = Cameras(torch.from_numpy(bank["K_pre"][i])[None], t["R"][i][None],
                      torch.tensor([[0.0, 0.0, float(generation["radius"])]]), S, S, None, ["input"])
        rgb = t["rgb"][i].float() / 255.0
        m = t["mask"][i].float()[..., None] / 255.0
        fit.predict(rgb, m, cam, input_camera=cam)
        r = fit.last_fit
        if r is None:
            Rs.append(t["R"][i])
            kps.append(torch.full((22, 3), float("nan")))
            continue
        Rs.append(t["R"][i] @ r.rotation.float())
        pb = posed_body(body, r.theta[None].float(), torch.zeros(1, body.num_bone_params), center, mm_to_unit)
        kps.append(pb["keypoints"][0] * r.scale.float())
    return {"R": torch.stack(Rs), "keypoints": torch.stack(kps)}


def evaluate_all(net: Any, body: Any, source: Any, generation: Dict[str, Any], body_cfg: Dict[str, Any],
                 prior_cfg: Dict[str, Any], train_bank: Dict[str, np.ndarray], cfg: PoseEvalConfig,
                 spec: BankSpec, center: str, mm_to_unit: float, progress: bool = True) -> Dict[str, Any]:
    """Scores of the estimator, retrieval and silhouette_fit on the held-out banks."""
    mm = 1.0 / mm_to_unit
    retrieval = BankRetrieval(train_bank)
    common = dict(split="eval", max_frames=cfg.max_frames, render_size=spec.render_size, input_size=spec.input_size,
                  input_fraction=spec.input_fraction, seed=cfg.seed)
    sets = {"eval4": BankSpec(views=["front", "back", "left", "right"], **common)}
    if cfg.sphere_views:
        sets["sphere"] = BankSpec(views_per_frame=cfg.sphere_views, **common)
    report: Dict[str, Any] = {}
    for name, bspec in sets.items():
        bank = load_or_build_bank(generation, body_cfg, prior_cfg, bspec, source, progress, cameras=True)
        t = bank_tensors(bank)
        frames = bank["frames"][bank["view_frame"]]
        s = score(net, body, t, center, mm_to_unit)
        per = {"estimator": method_scores(s["R_pred"], s["keypoints_pred"], t["R"], t["keypoints"], mm)}
        ret = retrieval.estimate(t["mask"].float().unsqueeze(-1) / 255.0)
        per["retrieval"] = method_scores(ret["R"], ret["keypoints"], t["R"], t["keypoints"], mm)
        block: Dict[str, Any] = {"n_views": int(len(frames)), "n_frames": int(len(bank["frames"]))}
        block["summary"] = {k: summarise(v) for k, v in per.items()}
        block["estimator_vs"] = {"retrieval": compare(per["estimator"], per["retrieval"], frames)}
        if name == "eval4" and cfg.silhouette_fit_every:
            keep = np.isin(bank["view_frame"], np.arange(0, len(bank["frames"]), cfg.silhouette_fit_every))
            rows = np.nonzero(keep)[0]
            t0 = time.time()
            sf = silhouette_fit_estimates(generation, body_cfg, bank, rows, body, center, mm_to_unit)
            sub = {k: v[rows] for k, v in t.items()}
            sub_scores = {"estimator": method_scores(s["R_pred"][rows], s["keypoints_pred"][rows], sub["R"],
                                                     sub["keypoints"], mm),
                          "retrieval": method_scores(ret["R"][rows], ret["keypoints"][rows], sub["R"], sub["keypoints"], mm),
                          "silhouette_fit": method_scores(sf["R"], sf["keypoints"], sub["R"], sub["keypoints"], mm)}
            block["silhouette_fit_subset"] = {
                "n_views": int(len(rows)), "seconds": round(time.time() - t0, 1),
                "summary": {k: summarise(v) for k, v in sub_scores.items()},
                "estimator_vs": {k: compare(sub_scores["estimator"], sub_scores[k], frames[rows])
                                 for k in ("retrieval", "silhouette_fit")}}
        report[name] = block
    return report


def report_markdown(report: Dict[str, Any]) -> str:
    out = []
    for name, block in report.items():
        out.append(f"### {name}: {block['n_views']} views of {block['n_frames']} held-out frames\n")
        out.append(markdown(block["summary"]))
        for other, c in block["estimator_vs"].items():
            out.append(_diff_line(other, c))
        sub = block.get("silhouette_fit_subset")
        if sub:
            out.append(f"\nsubset with silhouette_fit ({sub['n_views']} views, fit {sub['seconds']} s):\n")
            out.append(markdown(sub["summary"]))
            for other, c in sub["estimator_vs"].items():
                out.append(_diff_line(other, c))
        out.append("")
    return "\n".join(out)


def _diff_line(other: str, c: Dict[str, Any]) -> str:
    def f(d, unit):
        return "n/a" if d is None else f"{d['mean_diff']:+.1f}{unit} [{d['ci95'][0]:+.1f}, {d['ci95'][1]:+.1f}]"
    return (f"\nestimator − {other}: angle {f(c['angle'], '°')}, MPJPE raw {f(c['mpjpe_raw'], ' mm')}, "
            f"PA {f(c['mpjpe_pa'], ' mm')}\n")


__all__ = ["camera_keypoints", "method_scores", "summarise", "compare", "markdown", "PoseEvalConfig", "evaluate_all",
           "report_markdown", "silhouette_fit_estimates"]
