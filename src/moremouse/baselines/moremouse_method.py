"""A trained MoReMouse checkpoint as an evaluation method.

Loading a checkpoint never needs the DINOv2 weights folder: the checkpoint holds every weight, so
a ``dinov2`` encoder trained from ``pretrained=<folder or hub id>`` is rebuilt with random init
(``pretrained=None``) in the architecture read off the checkpoint's own encoder weights (see
:func:`dinov2_config_from_state`), and the checkpoint's weights then replace the random ones.
"""

from __future__ import annotations

import re
from typing import Any, Dict, Mapping, Optional

import torch
from torch import Tensor, nn

from ..cameras import Cameras
from ..errors import ConfigError, InputError, MoReMouseError
from ..registry import register
from ..utils.checkpoint import CheckpointError, load_state_dict_checked, load_training_checkpoint
from ..utils.config import plain_dict
from .base import ReconstructionMethod

#: where the Hugging Face ``Dinov2Model`` sits inside MoReMouseNet's state dict
DINOV2_PREFIX = "encoder.model."


def _swiglu_ratio(hidden: int, features: int) -> float:
    """The ``mlp_ratio`` for which transformers' SwiGLU FFN has ``features`` hidden units (an
    integer ratio when one fits: recent ``Dinov2Config`` versions accept only integers)."""
    def units(ratio: float) -> int:
        return (int(int(hidden * ratio) * 2 / 3) + 7) // 8 * 8

    fractions = (n / hidden for n in range(max(1, int(features * 1.5) - 16), int(features * 1.5) + 17))
    for ratio in (*range(1, 17), *fractions):
        if units(ratio) == features:
            return ratio
    raise ValueError(f"no mlp_ratio gives a SwiGLU FFN of {features} units at width {hidden}")


def dinov2_config_from_state(state: Mapping[str, Tensor], prefix: str = DINOV2_PREFIX) -> Dict[str, Any]:
    """``Dinov2Config`` fields of the ViT whose weights ``state`` holds under ``prefix``.

    Read off the tensors: hidden_size and patch_size (patch projection), image_size (position
    embeddings), num_hidden_layers (layer indices), mlp_ratio and use_swiglu_ffn (MLP weights),
    qkv_bias and use_mask_token (present keys). ``num_attention_heads`` changes no shape: it is
    taken as hidden_size / 64, the head width of every released DINOv2 (small 6, base 12,
    large 16, giant 24 heads); layer_norm_eps and the activation keep the DINOv2 defaults.
    """
    sd = {k[len(prefix):]: v for k, v in state.items() if k.startswith(prefix)}
    proj = sd.get("embeddings.patch_embeddings.projection.weight")
    pos = sd.get("embeddings.position_embeddings")
    layers = {int(m.group(1)) for k in sd for m in [re.match(r"encoder\.layer\.(\d+)\.", k)] if m}
    if proj is None or pos is None or not layers:
        raise ValueError(f"no DINOv2 weights under {prefix!r} (need the patch projection, position embeddings "
                         "and encoder layers)")
    hidden, patch = int(proj.shape[0]), int(proj.shape[-1])
    side = int(round((int(pos.shape[1]) - 1) ** 0.5))
    layer0 = {k[len("encoder.layer.0."):]: v for k, v in sd.items() if k.startswith("encoder.layer.0.")}
    swiglu = any(k.startswith(("mlp.gate_proj.", "mlp.weights_in.")) for k in layer0)
    if swiglu:
        out = layer0.get("mlp.down_proj.weight", layer0.get("mlp.weights_out.weight"))
        ratio = _swiglu_ratio(hidden, int(out.shape[1]))
    else:
        ratio = int(layer0["mlp.fc1.weight"].shape[0]) / hidden
    return dict(hidden_size=hidden, patch_size=patch, image_size=side * patch, num_hidden_layers=max(layers) + 1,
                num_attention_heads=max(1, hidden // 64), mlp_ratio=int(ratio) if float(ratio).is_integer() else ratio,
                use_swiglu_ffn=swiglu, use_mask_token="embeddings.mask_token" in sd,
                qkv_bias=any(k.endswith(("q_proj.bias", "query.bias")) for k in layer0))


def offline_model_config(model_cfg: Mapping[str, Any], state: Mapping[str, Tensor]) -> Dict[str, Any]:
    """``model_cfg`` with a pretrained ``dinov2`` encoder replaced by its random-init twin (same
    architecture, from ``state``), so building the network reads no weights from disk."""
    cfg = plain_dict(model_cfg)
    if cfg.get("pretrained_triposr") is not None:  # the checkpoint holds the weights it started from
        cfg["pretrained_triposr"] = None
    enc = plain_dict(cfg.get("encoder"))
    if enc.get("name") != "dinov2" or enc.get("pretrained", "facebook/dinov2-base") is None:
        return cfg
    enc["config"] = dinov2_config_from_state(state)  # a pretrained build ignored any ``config``
    enc["pretrained"] = None
    cfg["encoder"] = enc
    return cfg


def load_network(ckpt_path: str, map_location: str = "cpu") -> nn.Module:
    """MoReMouseNet from a Lightning checkpoint of :class:`MoReMouseSystem` (weights only; no
    DINOv2 files needed). One-line :class:`~moremouse.utils.checkpoint.CheckpointError` for an
    empty, corrupt or foreign file and for weights that do not fit the checkpoint's model config."""
    from ..models import MoReMouseNet

    ckpt = load_training_checkpoint(ckpt_path, map_location)
    try:
        model_cfg = ckpt["hyper_parameters"]["model"]
        state = {k[len("net."):]: v for k, v in ckpt["state_dict"].items() if k.startswith("net.")}
    except (KeyError, TypeError) as exc:
        raise CheckpointError(f"{ckpt_path}: not a moremouse training checkpoint (need hyper_parameters.model "
                              f"and state_dict with net.* weights)") from exc
    if not state:
        raise CheckpointError(f"{ckpt_path}: not a moremouse training checkpoint (no net.* weights in its state_dict)")
    try:
        model_cfg = offline_model_config(model_cfg, state)
    except (ValueError, KeyError, AttributeError) as exc:
        raise CheckpointError(f"{ckpt_path}: cannot read the encoder architecture off its weights ({exc})") from exc
    try:
        net = MoReMouseNet.from_config(model_cfg)
    except (ValueError, TypeError) as exc:  # e.g. a config key this version does not know
        if isinstance(exc, MoReMouseError):
            raise
        raise CheckpointError(f"{ckpt_path}: its model config does not build here "
                              f"({type(exc).__name__}: {' '.join(str(exc).split())[:200]})") from exc
    load_state_dict_checked(net, state, ckpt_path)
    return net.eval()


def _net_device(net: nn.Module) -> torch.device:
    p = next(iter(net.parameters()), None)
    return p.device if p is not None else torch.device("cpu")


def estimated_input_camera(estimator: Any, input_rgb: Tensor, input_mask: Tensor, input_camera: Cameras,
                           background: Any = 1.0) -> Cameras:
    """``input_camera`` with its orientation replaced by the pose estimator's viewpoint (the camera
    stays on its sphere: t = (0, 0, |t|), intrinsics kept), so nothing of the true pose is used."""
    from ..pose.infer import estimate_pose

    pose = estimate_pose(estimator, input_rgb.float().cpu(), input_mask.float().cpu(), background)
    r = float(input_camera.t[0].norm())
    t = torch.tensor([[0.0, 0.0, r]], dtype=input_camera.t.dtype)
    return Cameras(input_camera.K[:1].cpu(), pose.R[None].to(input_camera.R.dtype), t, input_camera.width,
                   input_camera.height, None if input_camera.dist is None else input_camera.dist[:1].cpu(),
                   list(input_camera.names[:1]), input_camera.near, input_camera.far)


def load_estimator(path: Optional[str]) -> Any:
    """The pose estimator at ``path`` (None = the released one)."""
    from ..pose.checkpoint import default_pose_checkpoint, load_pose_estimator

    return load_pose_estimator(path or default_pose_checkpoint())


VIEWPOINTS = ("given", "estimate")


@register("baseline", "moremouse")
class MoReMouseMethod(ReconstructionMethod):
    """MoReMouse (triplane LRM + NeRF) from a checkpoint (``ckpt_path``) or an in-memory network.
    ``device=None`` (default) keeps the network where it is (a network handed in after GPU
    training stays on the GPU; a checkpoint loads on the CPU); a device moves it there.

    ``viewpoint``: ``given`` (the protocol's input camera, whose orientation in the animal's frame is
    the truth: an ORACLE for a world-frame network) or ``estimate`` (that orientation from the pose
    estimator ``pose_estimator``, a ``moremouse-train-pose`` checkpoint, None = the released one).
    """

    label = "MoReMouse"
    uses_image = True

    def __init__(self, ckpt_path: Optional[str] = None, net: Optional[nn.Module] = None,
                 device: Optional[str] = None, label: Optional[str] = None, viewpoint: str = "given",
                 pose_estimator: Optional[str] = None, background: Any = 1.0) -> None:
        if (ckpt_path is None) == (net is None):
            raise ValueError("MoReMouseMethod needs exactly one of ckpt_path or net")
        if viewpoint not in VIEWPOINTS:
            raise ConfigError(f"moremouse: viewpoint must be one of {VIEWPOINTS}, got {viewpoint!r}")
        net = net if net is not None else load_network(ckpt_path)
        self.device = _net_device(net) if device is None else torch.device(device)
        self.net = net.to(self.device).eval()
        self.viewpoint, self.background = viewpoint, background
        self.estimator = load_estimator(pose_estimator) if viewpoint == "estimate" else None
        if label:
            self.label = label

    @torch.no_grad()
    def predict(self, input_rgb: Tensor, input_mask: Tensor, cameras: Cameras,
                input_camera: Optional[Cameras] = None) -> Dict[str, Tensor]:
        was_training = self.net.training
        self.net.eval()
        if self.estimator is not None:
            if input_camera is None:
                raise InputError("moremouse (viewpoint estimate) needs input_camera for its intrinsics and distance")
            input_camera = estimated_input_camera(self.estimator, input_rgb, input_mask, input_camera, self.background)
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
