"""``trellis``: TRELLIS, structured 3D latents (Xiang et al. 2025), official code and weights.

Conventions (microsoft/TRELLIS ``example.py``, ``trellis/utils/render_utils.py``,
``trellis/representations/gaussian/gaussian_model.py``): ``TrellisImageTo3DPipeline.from_pretrained(
"JeffreyXiang/TRELLIS-image-large")`` (or a local folder with ``pipeline.json``), ``pipeline.run(image,
seed=..., formats=["gaussian"])`` -> ``outputs["gaussian"][0]`` with ``get_xyz`` (N,3), ``get_scaling``
(N,3), ``get_rotation`` (N,4 wxyz), ``get_opacity`` (N,1) and ``get_features`` (N,1,3: degree-0 SH).
Its preprocessing crops the alpha box with a 1.2 margin (foreground 1/1.2 of the side) at 518² and
premultiplies by alpha (black background); the adapter gives it that image and skips its own
background removal (``preprocess_image=False``). TRELLIS generates in a canonical frame (z up; its
render cameras sit at r · (sin yaw cos pitch, cos yaw cos pitch, sin pitch)) with no input camera,
so the input view's yaw and the scale are estimated by silhouette alignment
(:func:`moremouse_upstream.canonical.search_yaw`, ours). CUDA: sparse convolutions (spconv) and
its attention kernels. Never run here (no package, weights, GPU).
"""

from __future__ import annotations

from typing import Any, Dict, List, Optional

import torch
from torch import Tensor

from moremouse.cameras import Cameras

from ..availability import Package, Weights, upstream_dir
from ..base import UpstreamMethod, find_file, render_gaussians, sh_dc_to_rgb
from ..canonical import search_yaw

REPO = "git clone --recurse-submodules https://github.com/microsoft/TRELLIS; . ./setup.sh --basic --xformers " \
       "--spconv (see its README); put the clone on PYTHONPATH"


class TrellisMethod(UpstreamMethod):
    """TRELLIS (image-conditioned structured latents) -> 3D Gaussians in a canonical frame; needs CUDA (never run here)."""

    key = "trellis"
    label = "TRELLIS"
    PACKAGES = (Package("trellis", REPO), Package("spconv", REPO), Package("utils3d", REPO))
    NEEDS_CUDA = True
    FRACTION = 1 / 1.2
    BACKGROUND = (0.0, 0.0, 0.0)
    INPUT_SIZE = 518

    @classmethod
    def weight_paths(cls, model_dir: Optional[str] = None, **_: Any) -> List[tuple]:
        d = upstream_dir("trellis") / "TRELLIS-image-large"
        w = Weights("model_dir", "TRELLIS-image-large folder (pipeline.json + ckpts/)",
                    "huggingface-cli download JeffreyXiang/TRELLIS-image-large --local-dir DIR")
        return [(w, *find_file(model_dir, d, "JeffreyXiang/TRELLIS-image-large", "pipeline.json"))]

    def __init__(self, model_dir: Optional[str] = None, seed: int = 1, yaw_steps: int = 24,
                 device: str = "cuda") -> None:
        self.check_available(model_dir=model_dir)
        from trellis.pipelines import TrellisImageTo3DPipeline  # upstream

        (_, path, _), = self.weight_paths(model_dir=model_dir)
        self.pipe = TrellisImageTo3DPipeline.from_pretrained(str(path.parent))
        self.pipe.to(torch.device(device))
        self.seed, self.yaw_steps = int(seed), int(yaw_steps)

    def _gaussians(self, img: Tensor, mask: Tensor) -> Dict[str, Tensor]:
        from PIL import Image

        rgba = torch.cat([img * mask, mask], -1).clamp(0, 1).numpy()
        out = self.pipe.run(Image.fromarray((rgba * 255).round().astype("uint8"), "RGBA"), seed=self.seed,
                            formats=["gaussian"], preprocess_image=False)
        g = out["gaussian"][0]
        return {"means": g.get_xyz, "quats": g.get_rotation, "scales": g.get_scaling,
                "opacities": g.get_opacity.reshape(-1), "colors": sh_dc_to_rgb(g.get_features[:, 0])}

    @torch.no_grad()
    def predict(self, input_rgb: Tensor, input_mask: Tensor, cameras: Cameras,
                input_camera: Optional[Cameras] = None) -> Dict[str, Tensor]:
        input_camera = self.require_input_camera(self.key, input_camera)
        img, mask, _ = self.upstream_input(input_rgb, input_mask)
        g = {k: v.float().cpu() for k, v in self._gaussians(img, mask).items()}

        def silhouette(p, cams):
            return render_gaussians(g["means"], g["quats"], g["scales"], g["opacities"], g["colors"], cams, p)["mask"]

        placement, _, _ = search_yaw(silhouette, input_mask, input_camera, steps=self.yaw_steps)
        return render_gaussians(g["means"], g["quats"], g["scales"], g["opacities"], g["colors"], cameras, placement)


__all__ = ["TrellisMethod"]
