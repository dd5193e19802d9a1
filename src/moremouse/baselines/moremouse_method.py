"""A trained MoReMouse checkpoint as an evaluation method."""

from __future__ import annotations

from pathlib import Path
from typing import Dict, Optional

import torch
from torch import Tensor, nn

from ..cameras import Cameras
from ..registry import register
from .base import ReconstructionMethod


def load_network(ckpt_path: str, map_location: str = "cpu") -> nn.Module:
    """MoReMouseNet from a Lightning checkpoint of :class:`MoReMouseSystem` (weights only)."""
    from ..models import MoReMouseNet

    path = Path(ckpt_path)
    if not path.is_file():
        raise FileNotFoundError(f"checkpoint not found: {ckpt_path}")
    ckpt = torch.load(path, map_location=map_location, weights_only=True)
    try:
        model_cfg = ckpt["hyper_parameters"]["model"]
        state = {k[len("net."):]: v for k, v in ckpt["state_dict"].items() if k.startswith("net.")}
    except (KeyError, TypeError) as exc:
        raise ValueError(f"{ckpt_path}: not a moremouse training checkpoint (need hyper_parameters.model "
                         f"and state_dict with net.* weights)") from exc
    net = MoReMouseNet.from_config(model_cfg)
    net.load_state_dict(state)
    return net.eval()


@register("baseline", "moremouse")
class MoReMouseMethod(ReconstructionMethod):
    """MoReMouse (triplane LRM + NeRF) from a checkpoint (``ckpt_path``) or an in-memory network."""

    label = "MoReMouse"
    uses_image = True

    def __init__(self, ckpt_path: Optional[str] = None, net: Optional[nn.Module] = None, device: str = "cpu",
                 label: Optional[str] = None) -> None:
        if (ckpt_path is None) == (net is None):
            raise ValueError("MoReMouseMethod needs exactly one of ckpt_path or net")
        self.net = (net if net is not None else load_network(ckpt_path)).to(device).eval()
        self.device = device
        if label:
            self.label = label

    @torch.no_grad()
    def predict(self, input_rgb: Tensor, input_mask: Tensor, cameras: Cameras,
                input_camera: Optional[Cameras] = None) -> Dict[str, Tensor]:
        was_training = self.net.training
        self.net.eval()
        input_R = None if input_camera is None else input_camera.R[:1].to(self.device)
        input_K = None if input_camera is None else input_camera.K[:1].to(self.device)
        input_t = None if input_camera is None else input_camera.t[:1].to(self.device)
        try:
            tri = self.net.encode(input_rgb[None].to(self.device), input_K, input_t, input_R)
            out = self.net.render_world(tri, cameras.to(self.device), input_R)
        finally:
            self.net.train(was_training)
        res = {"rgb": out["rgb"][0].clamp(0, 1).cpu(), "mask": out["opacity"][0].clamp(0, 1).cpu()}
        if "embedding" in out:
            res["embedding"] = out["embedding"][0].clamp(0, 1).cpu()
        return res
