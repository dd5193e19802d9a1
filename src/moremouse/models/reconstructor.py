"""MoReMouseNet: single image -> triplanes -> rendered views."""

from __future__ import annotations

from typing import Any, Dict, Mapping, Optional

from torch import Tensor, nn

from ..registry import build_from_cfg
from ..utils.config import plain_dict
from .nerf_renderer import CameraBatch

#: Top-level model-config keys that are not components: training hints read by the system.
HINT_KEYS = ("render_resolution", "rays_per_view")


class MoReMouseNet(nn.Module):
    """Encoder -> triplane decoder -> field (+ renderer), each built by registry key.

    Args:
        encoder, decoder, field, renderer: config nodes ``{name: key, ...kwargs}`` for the kinds
            ``encoder``, ``triplane_decoder``, ``field`` and ``volume_renderer``. The decoder's
            ``cross_attention_dim`` and the field's ``in_channels`` default to the widths of the
            component before them.
        render_resolution, rays_per_view: training hints kept as attributes (the training step
            renders target views at ``render_resolution``² and, when set, only ``rays_per_view``
            random pixels of each).
    """

    def __init__(self, encoder: Mapping[str, Any], decoder: Mapping[str, Any], field: Mapping[str, Any],
                 renderer: Mapping[str, Any], render_resolution: Optional[int] = None,
                 rays_per_view: Optional[int] = None):
        super().__init__()
        self.encoder = build_from_cfg("encoder", encoder)
        dec = plain_dict(decoder)
        dec.setdefault("cross_attention_dim", self.encoder.out_dim)
        self.decoder = build_from_cfg("triplane_decoder", dec)
        fld = plain_dict(field)
        fld.setdefault("in_channels", self.decoder.out_channels)
        self.field = build_from_cfg("field", fld)
        self.renderer = build_from_cfg("volume_renderer", renderer)
        self.render_resolution, self.rays_per_view = render_resolution, rays_per_view

    @classmethod
    def from_config(cls, cfg: Any, **overrides: Any) -> "MoReMouseNet":
        """Build from a ``model/*.yaml`` node (DictConfig or dict); unknown keys are an error."""
        d = plain_dict(cfg)
        d.update(overrides)
        unknown = set(d) - {"encoder", "decoder", "field", "renderer", *HINT_KEYS}
        if unknown:
            raise ValueError(f"model config: unknown keys {sorted(unknown)}; expected encoder, decoder, "
                             f"field, renderer and optionally {', '.join(HINT_KEYS)}")
        missing = {"encoder", "decoder", "field", "renderer"} - set(d)
        if missing:
            raise ValueError(f"model config is missing {sorted(missing)}")
        return cls(**d)

    @property
    def embedding_channels(self) -> int:
        return int(getattr(self.field, "embedding_channels", 0))

    def encode(self, images: Tensor) -> Tensor:
        """images (B, H, W, 3) channel-last (or (B, 3, H, W)) in [0, 1], any size (the encoder
        resizes) -> triplanes (B, 3, C_out, H_t, W_t)."""
        return self.decoder(self.encoder(images))

    def render(self, triplanes: Tensor, cameras: CameraBatch, pixels: Optional[Tensor] = None,
               **kwargs: Any) -> Dict[str, Tensor]:
        """Render triplanes from ``cameras`` (one ``Cameras`` of V views or B of them); see
        :meth:`moremouse.models.nerf_renderer.NeRFRenderer.forward` for ``pixels`` and the outputs."""
        return self.renderer(self.field, triplanes, cameras, pixels, **kwargs)

    def forward(self, images: Tensor, cameras: CameraBatch, pixels: Optional[Tensor] = None,
                **kwargs: Any) -> Dict[str, Tensor]:
        """encode + render; the dict also holds ``triplanes``."""
        triplanes = self.encode(images)
        out = self.render(triplanes, cameras, pixels, **kwargs)
        out["triplanes"] = triplanes
        return out

    def num_parameters(self, trainable_only: bool = False) -> Dict[str, int]:
        """Parameter counts per component and in total."""
        counts = {}
        for name in ("encoder", "decoder", "field", "renderer"):
            ps = getattr(self, name).parameters()
            counts[name] = sum(p.numel() for p in ps if p.requires_grad or not trainable_only)
        counts["total"] = sum(counts.values())
        return counts


__all__ = ["MoReMouseNet", "HINT_KEYS"]
