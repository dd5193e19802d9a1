"""``triposr_official``: TripoSR with its official checkpoint, through the in-framework ``model=triposr``.

TripoSR's renderer is pure PyTorch, so this adapter does not use the ``tsr`` package: it builds
moremouse's TripoSR configuration (``configs/model/triposr.yaml``) with the official checkpoint
mapped onto it (the ``pretrained_triposr`` model option, :mod:`moremouse.models.triposr_weights`)
and renders the triplanes with moremouse's NeRF renderer in the target cameras expressed in
TripoSR's frame.

TripoSR's conventions (VAST-AI-Research/TripoSR, ``tsr/system.py`` ``TSR.render`` defaults,
``tsr/utils.py`` ``get_spherical_cameras``, ``run.py`` preprocessing): input 512² (``cond_image_size``),
foreground resized to 0.85 of the side (``resize_foreground(image, 0.85)``), composited on grey 0.5;
the input view is the render camera at azimuth 0, elevation 0: at (1.9, 0, 0) looking at the origin,
z up, vertical FoV 40°. The in-framework network (``frame: input_view``, renderer ``axes: triposr``)
takes cameras in moremouse's input-view frame, in which that camera has rotation I and sits at
(0, 0, -1.9); its renderer turns the rays into TripoSR's axes. Weights: ``model.ckpt`` (+
``config.yaml``) of the Hugging Face model ``stabilityai/TripoSR``.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path
from typing import Any, Dict, List, Mapping, Optional

import torch
from torch import Tensor

from moremouse.cameras import Cameras

from ..alignment import UpstreamView, place
from ..availability import Weights, upstream_dir
from ..base import UpstreamMethod, find_file

#: TripoSR's input camera in the in-framework model frame (input-view frame: rotation I, origin 1.9 ahead)
VIEW = UpstreamView(torch.eye(3), torch.tensor([0.0, 0.0, 1.9]), 40.0, 512)
WEIGHTS = Weights("weights", "TripoSR model.ckpt",
                  "huggingface-cli download stabilityai/TripoSR model.ckpt config.yaml --local-dir DIR")
MAPPING_MODULE = "moremouse.models.triposr_weights"


def _config_path() -> Path:
    import moremouse.configs

    return Path(moremouse.configs.__file__).resolve().parent / "model" / "triposr.yaml"


class TripoSROfficial(UpstreamMethod):
    """TripoSR (official checkpoint) via the in-framework model=triposr; pure PyTorch (CPU or CUDA)."""

    key = "triposr_official"
    label = "TripoSR"
    FRACTION = 0.85
    BACKGROUND = (0.5, 0.5, 0.5)
    INPUT_SIZE = 512

    @classmethod
    def weight_paths(cls, weights: Optional[str] = None, **_: Any) -> List[tuple]:
        return [(WEIGHTS, *find_file(weights, upstream_dir("triposr") / "model.ckpt", "stabilityai/TripoSR"))]

    @classmethod
    def extra_missing(cls, model: Optional[Mapping[str, Any]] = None, **_: Any) -> List[str]:
        out = []
        if importlib.util.find_spec(MAPPING_MODULE) is None:
            out.append(f"module {MAPPING_MODULE} (the official-checkpoint mapping of model=triposr; "
                       "not in this moremouse version)")
        if model is None and not _config_path().exists():
            out.append(f"config {_config_path()} (model=triposr; not in this moremouse version)")
        return out

    def __init__(self, weights: Optional[str] = None, model: Optional[Mapping[str, Any]] = None,
                 device: Optional[str] = None) -> None:
        """``weights``: path of TripoSR's ``model.ckpt``; ``model``: a model config to use instead of
        ``configs/model/triposr.yaml`` (e.g. a small one with the official key layout in tests)."""
        self.check_available(weights=weights, model=model)
        from moremouse.models import MoReMouseNet
        from moremouse.utils.config import plain_dict

        cfg = plain_dict(model) if model is not None else _compose_model("triposr")
        cfg["pretrained_triposr"] = str(self.weight_paths(weights=weights)[0][1])
        self.device = torch.device(device or ("cuda" if torch.cuda.is_available() else "cpu"))
        self.net = MoReMouseNet.from_config(cfg).to(self.device).eval()

    @torch.no_grad()
    def predict(self, input_rgb: Tensor, input_mask: Tensor, cameras: Cameras,
                input_camera: Optional[Cameras] = None) -> Dict[str, Tensor]:
        input_camera = self.require_input_camera(self.key, input_camera)
        img, _, B = self.upstream_input(input_rgb, input_mask)
        placement = place(VIEW, B, input_camera)
        tri = self.net.encode(img[None].to(self.device))
        cams = placement.cameras_to_upstream(cameras.to("cpu")).to(self.device)
        out = self.net.render(tri, cams)
        return {"rgb": out["rgb"][0].clamp(0, 1).float().cpu(), "mask": out["opacity"][0].clamp(0, 1).float().cpu()}


def _compose_model(name: str) -> Dict[str, Any]:
    """The ``model=<name>`` node of moremouse's training config, composed as ``moremouse-train`` does."""
    from hydra import compose, initialize_config_module
    from omegaconf import OmegaConf

    with initialize_config_module(config_module="moremouse.configs", version_base="1.3"):
        cfg = compose(config_name="train", overrides=[f"model={name}"])
    return OmegaConf.to_container(cfg.model, resolve=True)


__all__ = ["TripoSROfficial", "VIEW"]
