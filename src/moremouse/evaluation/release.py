"""Figures that pin a released network down (:mod:`moremouse.weights`): its PSNR and mask IoU on
the first few held-out scenes of the embedded default's dense-view set, with fixed settings, so a
test can check that the shipped file still reproduces what its card says."""

from __future__ import annotations

from typing import Any, Dict

from .runner import EvalConfig, evaluate_methods

#: the check's evaluation settings (recorded in the card beside the figures)
CHECK_SETTINGS = {"max_scenes": 3, "hull_resolution": 32, "controls": False, "embedding_scores": False,
                  "preview_scenes": 0, "input_size": [64, 64]}


def release_check_figures(ckpt_path: str, data_root: str) -> Dict[str, Any]:
    """{psnr, ssim, iou, settings} of the checkpoint on the first held-out scenes (no LPIPS)."""
    from ..baselines.moremouse_method import MoReMouseMethod

    res = evaluate_methods({"moremouse": MoReMouseMethod(ckpt_path=ckpt_path)}, data_root,
                           EvalConfig(**CHECK_SETTINGS), progress=False)["moremouse"]
    return {"psnr": float(res["psnr"]), "ssim": float(res["ssim"]), "iou": float(res["iou"]),
            "settings": dict(CHECK_SETTINGS)}


#: the pose estimator's check: the 4 evaluation views of the first held-out frames
POSE_CHECK_FRAMES = 12


def pose_check_figures(ckpt_path: str) -> Dict[str, Any]:
    """{median_angle_deg, mpjpe_raw_mm, mpjpe_pa_mm, frames} of a pose-estimator checkpoint on the
    4 evaluation views of :data:`POSE_CHECK_FRAMES` held-out frames of the dataset it was trained on."""
    from ..pose.bank import BankSpec, load_or_build_bank
    from ..pose.checkpoint import load_pose_estimator
    from ..pose.train import bank_tensors, score
    from .pose_eval import method_scores, summarise

    est = load_pose_estimator(ckpt_path)
    data = est.hyper_parameters["data"]
    bank = load_or_build_bank(data["generation"], est.hyper_parameters["body"], data["pose_prior"],
                              BankSpec(split="eval", max_frames=POSE_CHECK_FRAMES, views=["front", "back", "left", "right"],
                                       input_size=est.input_size, input_fraction=est.input_fraction),
                              progress=False, cameras=True)
    t = bank_tensors(bank)
    s = score(est.net, est.body, t, est.center, est.mm_to_unit)
    summ = summarise(method_scores(s["R_pred"], s["keypoints_pred"], t["R"], t["keypoints"], 1.0 / est.mm_to_unit))
    return {"median_angle_deg": summ["median_angle_deg"], "mpjpe_raw_mm": summ["mpjpe_raw_mm"]["all"],
            "mpjpe_pa_mm": summ["mpjpe_pa_mm"]["all"], "frames": POSE_CHECK_FRAMES}


__all__ = ["CHECK_SETTINGS", "release_check_figures", "POSE_CHECK_FRAMES", "pose_check_figures"]
