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


__all__ = ["CHECK_SETTINGS", "release_check_figures"]
