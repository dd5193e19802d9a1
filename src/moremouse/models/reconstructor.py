"""MoReMouseNet: single image -> triplanes -> rendered views."""

from __future__ import annotations

from typing import Any, Dict, Mapping, Optional, Sequence, Union

import torch
from torch import Tensor, nn

from ..errors import ConfigError
from ..registry import build_from_cfg, unknown_options
from ..utils.config import plain_dict
from ..cameras import Cameras
from .lifting import LIFTS, PIXEL_ENCODERS, PixelAlignedField, ProjectiveLift, tokens_to_grid
from .nerf_renderer import CameraBatch

#: Top-level model-config keys that are not components: training hints read by the system.
HINT_KEYS = ("render_resolution", "rays_per_view", "patch_size", "patch_stride", "frame", "input_camera", "lift",
             "pixel_encoder", "pretrained_triposr")
#: ``world``: triplanes live in the dense-view scene frame (the network must infer the input
#: viewpoint from the image); ``input_view``: the scene is rotated about the origin so that the
#: input camera has rotation I (as in LRM / TripoSR: the triplanes are aligned with the input
#: image, target cameras are expressed relative to the input camera).
FRAMES = ("world", "input_view")
#: ``none``: the image alone (TripoSR); ``intrinsics``: one extra context token encodes the
#: intrinsics of the preprocessed input image (LRM conditions on its input camera), so the network
#: knows the zoom that the scale normalisation applied.
INPUT_CAMERA = ("none", "intrinsics")
#: width of the shallow pixel feature map of the pixel lifts
PIXEL_CHANNELS = 16
#: attribute of the triplanes returned by ``encode`` that carries a pixel-aligned model's image
#: conditioning (features, camera) to ``render``
CONDITION_ATTR = "_moremouse_pixel_condition"
#: attribute of the triplanes returned by ``encode`` that carries the image tokens (B, L, C_img) to
#: renderers that read them (the point decoder of ``volume_renderer: triplane_gaussians``)
TOKENS_ATTR = "_moremouse_image_tokens"


class IntrinsicsToken(nn.Module):
    """(B,3,3) pixel intrinsics of a (H, W) image -> (B, 1, D) token from
    (log fx/W, log fy/H, cx/W - 1/2, cy/H - 1/2)."""

    def __init__(self, dim: int):
        super().__init__()
        self.mlp = nn.Sequential(nn.Linear(4, dim), nn.SiLU(), nn.Linear(dim, dim))

    def forward(self, K: Tensor, height: int, width: int) -> Tensor:
        K = K.to(self.mlp[0].weight)
        feats = torch.stack([torch.log(K[:, 0, 0] / width), torch.log(K[:, 1, 1] / height),
                             K[:, 0, 2] / width - 0.5, K[:, 1, 2] / height - 0.5], -1)
        return self.mlp(feats).unsqueeze(1)


class MoReMouseNet(nn.Module):
    """Encoder -> triplane decoder -> field (+ renderer), each built by registry key.

    Args:
        encoder, decoder, field, renderer: config nodes ``{name: key, ...kwargs}`` for the kinds
            ``encoder``, ``triplane_decoder``, ``field`` and ``volume_renderer``. The decoder's
            ``cross_attention_dim`` and the field's ``in_channels`` default to the widths of the
            component before them.
        render_resolution, rays_per_view, patch_size, patch_stride: training hints kept as
            attributes. The training step renders target views at ``render_resolution``², or, when
            set, only ``rays_per_view`` random pixels of each, or one random ``patch_size``² patch
            of pixels ``patch_stride`` apart (at most one of the two).
        frame: the reconstruction frame, one of :data:`FRAMES` (default ``world``, the frame of
            checkpoints written before the option existed).
        input_camera: input-camera conditioning, one of :data:`INPUT_CAMERA` (default ``none``).
        lift: ``none`` (the paper's learned triplane queries only) or one of our own additions,
            ``project``, ``project_skip``, ``project_pixels``, ``pixel_aligned``: image features
            back-projected through the input camera, see :mod:`moremouse.models.lifting`.
        pixel_encoder: the pixel feature map of the ``project_pixels`` / ``pixel_aligned`` lifts, one
            of :data:`~moremouse.models.lifting.PIXEL_ENCODERS`: ``shallow`` (two 3×3 convolutions,
            the default of checkpoints written before the option existed) or ``unet`` (a small U-Net
            whose features see the whole input image).
        pretrained_triposr: None, or a folder / file with the official TripoSR weights, mapped onto
            a ``model=triposr`` network by :mod:`moremouse.models.triposr_weights` (strict).
    """

    def __init__(self, encoder: Mapping[str, Any], decoder: Mapping[str, Any], field: Mapping[str, Any],
                 renderer: Mapping[str, Any], render_resolution: Optional[int] = None,
                 rays_per_view: Optional[int] = None, patch_size: Optional[int] = None, patch_stride: int = 1,
                 frame: str = "world", input_camera: str = "none", lift: str = "none",
                 pixel_encoder: str = "shallow", pretrained_triposr: Optional[str] = None):
        super().__init__()
        if rays_per_view and patch_size:
            raise ConfigError(f"model: set rays_per_view ({rays_per_view}) or patch_size ({patch_size}), not both")
        if patch_size is not None and (int(patch_size) < 1 or int(patch_stride) < 1):
            raise ConfigError(f"model: patch_size and patch_stride must be >= 1, got {patch_size}, {patch_stride}")
        if frame not in FRAMES:
            raise ConfigError(f"model.frame must be one of {FRAMES}, got {frame!r}")
        if input_camera not in INPUT_CAMERA:
            raise ConfigError(f"model.input_camera must be one of {INPUT_CAMERA}, got {input_camera!r}")
        if lift not in LIFTS:
            raise ConfigError(f"model.lift must be one of {LIFTS}, got {lift!r}")
        if pixel_encoder not in PIXEL_ENCODERS:
            raise ConfigError(f"model.pixel_encoder must be one of {sorted(PIXEL_ENCODERS)}, got {pixel_encoder!r}")
        self.frame, self.input_camera, self.lift = frame, input_camera, lift
        self.encoder = build_from_cfg("encoder", encoder)
        dec = plain_dict(decoder)
        dec.setdefault("cross_attention_dim", self.encoder.out_dim)
        self.decoder = build_from_cfg("triplane_decoder", dec)
        fld = plain_dict(field)
        fld.setdefault("in_channels", self.decoder.out_channels)
        if lift == "pixel_aligned":
            fld["point_channels"] = PIXEL_CHANNELS + 3  # pixel features + position
        self.field = build_from_cfg("field", fld)
        rnd = plain_dict(renderer)  # a renderer that takes these widths (triplane_gaussians) gets them filled in
        takes = unknown_options("volume_renderer", rnd["name"], ())[1] if "name" in rnd else []
        for key, width in (("context_dim", self.encoder.out_dim), ("triplane_channels", self.decoder.out_channels)):
            if key in takes:
                rnd.setdefault(key, width)
        self.renderer = build_from_cfg("volume_renderer", rnd)
        self.camera_token = IntrinsicsToken(self.encoder.out_dim) if input_camera == "intrinsics" else None
        self.lifter = self.plane_lifter = self.pixel_features = None
        radius = float(plain_dict(field).get("radius", 0.87))
        if lift != "none":
            self.lifter = ProjectiveLift(self.encoder.out_dim, self.decoder.channels, self.decoder.plane_size, radius)
        if lift in ("project_pixels", "pixel_aligned"):
            self.pixel_features = PIXEL_ENCODERS[pixel_encoder](PIXEL_CHANNELS)
        if lift in ("project_skip", "project_pixels"):
            width = self.encoder.out_dim if self.pixel_features is None else self.pixel_features.channels
            self.plane_lifter = ProjectiveLift(width, self.decoder.out_channels, self.decoder.resolution, radius)
        self.render_resolution, self.rays_per_view = render_resolution, rays_per_view
        self.patch_size, self.patch_stride = patch_size, int(patch_stride)
        if pretrained_triposr is not None:  # model=triposr: the official TripoSR weights (triposr_weights.py)
            from .triposr_weights import apply_triposr_weights
            apply_triposr_weights(self, pretrained_triposr)

    @classmethod
    def from_config(cls, cfg: Any, **overrides: Any) -> "MoReMouseNet":
        """Build from a ``model/*.yaml`` node (DictConfig or dict); unknown keys are an error."""
        d = plain_dict(cfg)
        d.update(overrides)
        unknown = set(d) - {"encoder", "decoder", "field", "renderer", *HINT_KEYS}
        if unknown:
            raise ConfigError(f"model config: unknown keys {sorted(unknown)}; expected encoder, decoder, "
                             f"field, renderer and optionally {', '.join(HINT_KEYS)}")
        missing = {"encoder", "decoder", "field", "renderer"} - set(d)
        if missing:
            raise ConfigError(f"model config is missing {sorted(missing)}")
        return cls(**d)

    @property
    def embedding_channels(self) -> int:
        return int(getattr(self.field, "embedding_channels", 0))

    def encode(self, images: Tensor, input_K: Optional[Tensor] = None, input_t: Optional[Tensor] = None,
               input_R: Optional[Tensor] = None) -> Tensor:
        """images (B, H, W, 3) channel-last (or (B, 3, H, W)) in [0, 1], any size (the encoder
        resizes) -> triplanes (B, 3, C_out, H_t, W_t). ``input_K`` (B,3,3): intrinsics of the
        images as given (after preprocessing), needed with ``input_camera: intrinsics`` and a lift;
        ``input_t`` (B,3), ``input_R`` (B,3,3): the input camera's world pose (a lift; the
        ``input_view`` frame needs only ``input_t``)."""
        tokens = self.encoder(images)
        h, w = images.shape[1:3] if images.shape[-1] == 3 else images.shape[2:4]
        bias = skip = condition = None
        if self.lifter is not None:
            bias, skip, condition = self._lift(images, tokens, input_K, input_t, input_R, (h, w))
        if self.camera_token is not None:
            if input_K is None:
                raise ValueError("this model is conditioned on the input camera (model.input_camera=intrinsics): "
                                 "pass the intrinsics of the preprocessed input image (input_K_pre)")
            tokens = torch.cat([tokens, self.camera_token(input_K.expand(tokens.shape[0], 3, 3), h, w)], 1)
        triplanes = self.decoder(tokens) if bias is None else self.decoder(tokens, bias)
        triplanes = triplanes if skip is None else triplanes + skip
        if condition is not None:
            setattr(triplanes, CONDITION_ATTR, condition)
        setattr(triplanes, TOKENS_ATTR, tokens)
        return triplanes

    def _lift(self, images: Tensor, tokens: Tensor, input_K: Optional[Tensor], input_t: Optional[Tensor],
              input_R: Optional[Tensor], image_hw: tuple):
        """(query bias, output-plane skip or None, pixel condition or None) of the lifts."""
        if input_K is None or input_t is None or (self.frame == "world" and input_R is None):
            raise ConfigError(f"this model lifts image features through the input camera (model.lift={self.lift}): "
                             "pass the preprocessed input intrinsics (input_K_pre) and the input pose "
                             "(input_t; input_R in the world frame)")
        b = tokens.shape[0]
        R = input_R if self.frame == "world" else torch.eye(3, device=tokens.device).expand(b, 3, 3)
        cam = (input_K, R, input_t)
        patches = tokens_to_grid(tokens, self.encoder.grid_size)
        pixels = None if self.pixel_features is None else self.pixel_features(images)
        bias, skip, condition = self.lifter(patches, *cam, image_hw), None, None
        if self.plane_lifter is not None:
            r = self.decoder.resolution
            skip = self.plane_lifter(patches if pixels is None else pixels, *cam, image_hw)
            skip = skip.view(b, 3, r, r, self.decoder.out_channels).permute(0, 1, 4, 2, 3)
        if self.lift == "pixel_aligned":
            condition = (pixels, *cam, image_hw)
        return bias, skip, condition

    def render(self, triplanes: Tensor, cameras: CameraBatch, pixels: Optional[Tensor] = None,
               **kwargs: Any) -> Dict[str, Tensor]:
        """Render triplanes from ``cameras`` (one ``Cameras`` of V views or B of them); see
        :meth:`moremouse.models.nerf_renderer.NeRFRenderer.forward` for ``pixels`` and the outputs."""
        return self.renderer(self.conditioned_field(triplanes), triplanes, cameras, pixels, **kwargs)

    def conditioned_field(self, triplanes: Tensor) -> nn.Module:
        """The field to query for ``triplanes`` as :meth:`encode` returned them:
        ``field(triplanes, points (B,N,3), heads=[...]) -> {head: (B,N,k)}`` (points in the model
        frame). A pixel-aligned model's field also reads the input image's features."""
        if self.lift != "pixel_aligned":
            return self.field
        condition = getattr(triplanes, CONDITION_ATTR, None)
        if condition is None:
            raise ValueError("this model is pixel-aligned (model.lift=pixel_aligned): render the triplanes exactly "
                             "as encode() returned them (they carry the input image's features)")
        return PixelAlignedField(self.field, *condition)

    def render_world(self, triplanes: Tensor, cameras: Union[Cameras, Sequence[Cameras]],
                     input_R: Optional[Tensor] = None, pixels: Optional[Tensor] = None,
                     **kwargs: Any) -> Dict[str, Tensor]:
        """Render target ``cameras`` given in the scene (world) frame.

        Args:
            triplanes: (B,3,C,H,W); cameras: one ``Cameras`` (every element) or B of them.
            input_R: (B,3,3) or (3,3) world-to-camera rotations of the input views (needed in
                the ``input_view`` frame). Rendered normals come back in world coordinates.
        """
        if self.frame == "world":
            return self.render(triplanes, cameras, pixels, **kwargs)
        if input_R is None:
            raise ConfigError("this model reconstructs in the input-view frame (model.frame=input_view): "
                             "pass the input camera's rotation to render world-frame target cameras")
        # X_model = Q · X_world with Q = R_input: the input camera gets rotation I
        b = triplanes.shape[0]
        Q = input_R.expand(b, 3, 3) if input_R.dim() == 2 else input_R
        cams = [cameras] * b if isinstance(cameras, Cameras) else list(cameras)
        out = self.render(triplanes, [c.rotate_world(Q[i]) for i, c in enumerate(cams)], pixels, **kwargs)
        if "normal" in out:  # n_world = Qᵀ n_model, per batch element
            n = out["normal"]
            q = Q.to(n).view(b, *([1] * (n.dim() - 2)), 3, 3)
            out["normal"] = (q.transpose(-1, -2) @ n.unsqueeze(-1)).squeeze(-1)
        return out

    def forward(self, images: Tensor, cameras: CameraBatch, pixels: Optional[Tensor] = None,
                input_K: Optional[Tensor] = None, input_t: Optional[Tensor] = None,
                input_R: Optional[Tensor] = None, **kwargs: Any) -> Dict[str, Tensor]:
        """encode + render (cameras in the model frame); the dict also holds ``triplanes``."""
        triplanes = self.encode(images, input_K, input_t, input_R)
        out = self.render(triplanes, cameras, pixels, **kwargs)
        out["triplanes"] = triplanes
        return out

    def num_parameters(self, trainable_only: bool = False) -> Dict[str, int]:
        """Parameter counts per component and in total."""
        counts = {}
        for name in ("encoder", "decoder", "field", "renderer", "camera_token", "lifter", "plane_lifter",
                     "pixel_features"):
            if getattr(self, name) is None:
                continue
            ps = getattr(self, name).parameters()
            counts[name] = sum(p.numel() for p in ps if p.requires_grad or not trainable_only)
        counts["total"] = sum(counts.values())
        return counts


__all__ = ["MoReMouseNet", "HINT_KEYS"]
