"""AGAM: the animatable Gaussian mouse avatar (UV-space Gaussians driven by the body model's LBS,
attribute maps from StyleUNets), trained on multi-view captures (system ``agam``).

Importing this package does not import Lightning; the system lives in :mod:`.system`
(registered on first lookup of ``system`` key ``agam``, see ``DEFERRED_BUILTINS``)."""

from .loss import AvatarLoss
from .model import AGAMAvatar, MAP_CHANNELS, build_avatar
from .styleunet import ModulatedConv2d, StyleUNet
from .uv_layout import UVLayout, build_uv_layout

__all__ = ["AGAMAvatar", "AvatarLoss", "MAP_CHANNELS", "ModulatedConv2d", "StyleUNet", "UVLayout", "build_avatar",
           "build_uv_layout"]
