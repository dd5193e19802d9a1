"""The interface every compared reconstruction method implements (registry kind ``baseline``)."""

from __future__ import annotations

import abc
from typing import Dict, Optional

from torch import Tensor

from ..cameras import Cameras
from ..errors import InputError


class ReconstructionMethod(abc.ABC):
    """A single-image reconstruction method seen through its novel-view renders.

    ``predict`` receives one preprocessed input view (as at inference: mask centroid at the image
    centre, scale normalised — :func:`moremouse.data.preprocess_input`) and the cameras of the
    views to synthesise, in the dense-view scene frame (mouse at the origin, mm / 180), plus the
    input view's own camera (methods that reconstruct relative to the input view need its pose).
    The full contract (frames, value ranges, devices, optional outputs, plug-ins) is
    ``docs/methods.md``; :func:`moremouse.baselines.contract_check.check_method` tests a method
    against it.
    """

    #: Short human-readable label for tables.
    label: str = "method"
    #: Whether predictions depend on the input image. Evaluation scores every such method also
    #: with blank and shuffled inputs (input controls) and flags it when it does not beat them;
    #: references that ignore the image by design (template, mean_target) set False.
    uses_image: bool = True
    #: Whether the input controls can be run: False for methods whose renders were made
    #: elsewhere from the real inputs only (``external_renders``); evaluation then skips the
    #: controls for it and reports "controls not available".
    supports_controls: bool = True
    #: Whether ``predict`` takes the keywords ``scene`` (the dataset's scene index) and
    #: ``target_views`` (the scene's view index of every camera in ``cameras``);
    #: ``evaluate_methods`` passes them only to methods that set this True.
    needs_scene: bool = False

    @abc.abstractmethod
    def predict(self, input_rgb: Tensor, input_mask: Tensor, cameras: Cameras,
                input_camera: Optional[Cameras] = None) -> Dict[str, Tensor]:
        """Args:
            input_rgb: (H,W,3) in [0,1]; input_mask: (H,W,1).
            cameras: V target cameras.
            input_camera: the camera (1 view) of the input image as given: its pose and its
                intrinsics after preprocessing (``A · K``).
        Returns:
            ``{"rgb": (V,H,W,3) in [0,1], "mask": (V,H,W,1) in [0,1]}`` (+ optional ``embedding``
            (V,H,W,3) in [0,1]; optional ``mesh`` ``{"vertices": (N,3), "faces": (F,3) long}`` or
            ``gaussians`` ``{"means": (N,3), "quats": (N,4), "scales": (N,3), "opacities": (N,),
            "colors": (N,3)}`` in the scene frame), float tensors on the CPU, H, W =
            ``cameras.height``, ``cameras.width``; the inputs are not modified and the same inputs
            give the same outputs.
        """


def input_view_mask(who: str, purpose: str, input_mask: Tensor, input_camera: Optional[Cameras]) -> Tensor:
    """The (H,W) float CPU mask of a method that works in the input camera, after checking that the
    camera is there, is one view and has the mask's size (one-line :class:`InputError` otherwise).

    ``who``: the method's name; ``purpose``: what it needs the camera for (ends the error message)."""
    if input_camera is None:
        raise InputError(f"{who} needs input_camera (the input view's pose and preprocessed intrinsics A·K) to "
                         f"{purpose}; got None")
    m = input_mask[..., 0] if input_mask.dim() == 3 else input_mask
    if m.dim() != 2 or len(input_camera) != 1:
        raise InputError(f"{who}: input_mask must be (H,W,1) and input_camera one view; got mask "
                         f"{tuple(input_mask.shape)}, {len(input_camera)} camera(s)")
    if (input_camera.height, input_camera.width) != tuple(m.shape):
        raise InputError(f"{who}: input_camera is {input_camera.width}x{input_camera.height} but the mask is "
                         f"{m.shape[1]}x{m.shape[0]}; give the camera of the preprocessed input")
    return m.detach().float().cpu()
