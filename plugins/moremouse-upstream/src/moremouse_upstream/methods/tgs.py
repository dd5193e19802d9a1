"""``triplane_gs_official``: TriplaneGaussian (Zou et al. 2024), official code and weights.

Conventions (VAST-AI-Research/TriplaneGaussian ``infer.py``, ``config.yaml``, ``tgs/data.py``
``CustomImageOrbitDataset`` with ``relative_pose: true``): input 252² (``cond_width``/``cond_height``),
RGBA composited on white (``background_color``), input camera c2w ``[[0,0,1,d],[1,0,0,0],[0,1,0,0]]``
with its y/z columns negated (OpenCV), i.e. at (d, 0, 0) looking at the origin, z up, vertical FoV 40°
(``cond_fovy_deg``), d = 1.9 (``--cam_dist`` default). Output: 3D Gaussians (``out["3dgs"]``),
rendered here by moremouse's splatter with their degree-0 colour. Weights: ``model_lvis_rel.ckpt``
of the Hugging Face model ``VAST-AI/TriplaneGaussian``. CUDA: its point-cloud upsampler
(``pointnet2_ops``) and rasteriser are CUDA extensions. Never run here (no package, weights, GPU).
"""

from __future__ import annotations

from typing import Any, Dict, List, Optional

import torch
from torch import Tensor

from moremouse.cameras import Cameras

from ..alignment import look_at_view, place
from ..availability import Package, Weights, upstream_dir
from ..base import UpstreamMethod, find_file, render_gaussians, sh_dc_to_rgb

DISTANCE, FOV, SIZE = 1.9, 40.0, 252
VIEW = look_at_view((DISTANCE, 0.0, 0.0), (0.0, 0.0, 1.0), FOV, SIZE)
REPO = "git clone https://github.com/VAST-AI-Research/TriplaneGaussian; pip install -r requirements.txt " \
       "(+ its pointnet2_ops_lib and diff-gaussian-rasterization); put the clone on PYTHONPATH"


class TriplaneGSOfficial(UpstreamMethod):
    """TriplaneGaussian (official code + model_lvis_rel.ckpt) -> 3D Gaussians; needs CUDA (never run here)."""

    key = "triplane_gs_official"
    label = "Triplane-GS"
    PACKAGES = (Package("tgs", REPO), Package("pointnet2_ops", REPO))
    NEEDS_CUDA = True
    FRACTION = 0.85  # ours: TGS segments with SAM and does not fix a ratio; the LRM-family 0.85 of TripoSR
    BACKGROUND = (1.0, 1.0, 1.0)
    INPUT_SIZE = SIZE

    @classmethod
    def weight_paths(cls, weights: Optional[str] = None, config: Optional[str] = None, **_: Any) -> List[tuple]:
        w = Weights("weights", "model_lvis_rel.ckpt",
                    "huggingface-cli download VAST-AI/TriplaneGaussian model_lvis_rel.ckpt --local-dir DIR")
        c = Weights("config", "TriplaneGaussian config.yaml", "it is config.yaml at the root of the repository",
                    kind="config")
        d = upstream_dir("triplane_gs")
        return [(w, *find_file(weights, d / "model_lvis_rel.ckpt", "VAST-AI/TriplaneGaussian")),
                (c, *find_file(config, d / "config.yaml"))]

    def __init__(self, weights: Optional[str] = None, config: Optional[str] = None, device: str = "cuda") -> None:
        self.check_available(weights=weights, config=config)
        from tgs.utils.config import load_config  # upstream
        from infer import TGS  # upstream: infer.py at the repository root defines the TGS module

        (_, w, _), (_, c, _) = self.weight_paths(weights=weights, config=config)
        cfg = load_config(str(c))
        cfg.system.weights = str(w)
        self.device = torch.device(device)
        self.cfg = cfg
        self.model = TGS(cfg=cfg.system).to(self.device).eval()

    def _batch(self, img: Tensor, mask: Tensor) -> Dict[str, Any]:
        """The conditioning batch ``tgs.data.CustomImageOrbitDataset`` builds (one view, relative pose)."""
        K = VIEW.K
        Kn = K.clone()
        Kn[0] /= SIZE
        Kn[1] /= SIZE
        c2w = torch.tensor([[0, 0, -1, DISTANCE], [1, 0, 0, 0], [0, -1, 0, 0], [0, 0, 0, 1]], dtype=torch.float32)
        d = self.device
        return {"rgb_cond": img[None, None].to(d), "mask_cond": mask[None, None].to(d),
                "c2w_cond": c2w[None, None].to(d), "intrinsic_cond": K[None, None].to(d),
                "intrinsic_normed_cond": Kn[None, None].to(d), "index": torch.zeros(1, dtype=torch.long),
                "view_index": torch.zeros(1, 1, dtype=torch.long), "height": SIZE, "width": SIZE,
                "background_color": torch.ones(1, 3, device=d), "c2w": c2w[None, None].to(d),
                "intrinsic": K[None, None].to(d), "intrinsic_normed": Kn[None, None].to(d)}

    @torch.no_grad()
    def predict(self, input_rgb: Tensor, input_mask: Tensor, cameras: Cameras,
                input_camera: Optional[Cameras] = None) -> Dict[str, Tensor]:
        input_camera = self.require_input_camera(self.key, input_camera)
        img, mask, B = self.upstream_input(input_rgb, input_mask)
        out = self.model._forward(self._batch(img, mask))
        gs = out["3dgs"][0]  # tgs.models.renderer.GaussianModel: xyz, opacity, rotation (wxyz), scaling, shs (N,K,3)
        return render_gaussians(gs.xyz, gs.rotation, gs.scaling, gs.opacity, sh_dc_to_rgb(gs.shs[:, 0]),
                                cameras, place(VIEW, B, input_camera))


__all__ = ["TriplaneGSOfficial", "VIEW"]
