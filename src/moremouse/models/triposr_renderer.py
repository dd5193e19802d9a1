"""TripoSR's triplane NeRF renderer conventions on top of the project's ``nerf`` renderer
(registry kind ``volume_renderer``, key ``triposr_nerf``).

What TripoSR's ``TriplaneNeRFRenderer`` does differently from :class:`~.nerf_renderer.NeRFRenderer`
(each one an option here, TripoSR's value the default):

* ``bounds: box``: samples lie on the ray's segment inside the cube [-r', r']³ with r' =
  (1 - 10⁻³)·radius, entry clamped to 0; rays whose segment is at most 0.01 long render nothing
  (TripoSR's ``rays_intersect_bbox``). ``sphere`` = ours (the segment inside |x| = radius).
* ``step: normalized``: every sample's step is δ = 1/num_samples whatever the segment's length
  (TripoSR integrates in the segment's [0, 1] parameter: its ``deltas = t_vals[1:] - t_vals[:-1]``);
  ``metric`` = ours (δ = segment length / num_samples).
* ``axes: triposr``: the triplanes live in TripoSR's frame, in which the input camera sits on +x
  looking at the origin with +z up and image right = +y (``get_spherical_cameras`` at azimuth 0,
  elevation 0). Rays given in the project's ``input_view`` frame (input camera rotation I: camera
  x right, y down, z forward) are turned by :data:`TRIPOSR_AXES` before the field is queried, so a
  point p is looked up at M·p; rendered normals are turned back. ``none`` = query at p.

Unchanged and equal in both: bin-midpoint samples in eval mode (training mode jitters within the
bins, ours), 1 - exp(-σδ) alphas, white background (``comp_rgb += 1 - opacity``), σ = act(raw +
density_bias) with TripoSR's ``exp`` and bias -1, sigmoid colours, xy / xz / yz planes sampled
bilinearly with ``align_corners=False`` and zero padding, concatenated plane-major. TripoSR's
transmittance adds 1e-10 to each factor of its cumulative product; ours does not (a difference of
at most S·1e-10 in each weight).
"""

from __future__ import annotations

import inspect
from typing import Dict, Optional, Sequence, Tuple

import torch
from torch import Tensor, nn

from ..errors import ConfigError
from ..registry import register
from .nerf_renderer import NeRFRenderer, background_tensor, composite_background
from .rays import ray_sphere_intersect, sample_along_rays

#: M with p_TripoSR = M · p_input_view: camera right (+x) -> +y, camera down (+y) -> -z, camera
#: forward (+z) -> -x (the input camera at -z·d in the input-view frame lands at +x·d)
TRIPOSR_AXES = ((0.0, 0.0, -1.0), (1.0, 0.0, 0.0), (0.0, -1.0, 0.0))
#: TripoSR's cube shrink factor and shortest rendered segment (``rays_intersect_bbox``)
BOX_SHRINK = 1e-3
BOX_MIN_LENGTH = 0.01


def ray_box_intersect(origins: Tensor, dirs: Tensor, radius: float, shrink: float = BOX_SHRINK,
                      min_length: float = BOX_MIN_LENGTH) -> Tuple[Tensor, Tensor, Tensor]:
    """Entry / exit distances of rays through the cube [-r', r']³, r' = (1 - shrink)·radius (slab method).

    Args:
        origins, dirs: (..., 3); direction components below 1e-6 in magnitude count as 1e-6.
    Returns:
        t_near (...) clamped to >= 0, t_far (...), hit (...) bool = t_far - t_near > min_length;
        t_near = t_far = 0 where not hit.
    """
    half = (1.0 - shrink) * radius
    d = torch.where(dirs.abs() < 1e-6, torch.full_like(dirs, 1e-6), dirs)
    a, b = (half - origins) / d, (-half - origins) / d
    t_near = torch.minimum(a, b).amax(-1).clamp_min(0.0)
    t_far = torch.maximum(a, b).amin(-1)
    hit = t_far - t_near > min_length
    zero = torch.zeros_like(t_near)
    return torch.where(hit, t_near, zero), torch.where(hit, t_far, zero), hit


@register("volume_renderer", "triposr_nerf")
class TripoSRNeRFRenderer(NeRFRenderer):
    """The ``nerf`` renderer with TripoSR's ray bounds, step and axis convention (module doc).

    Args: those of :class:`NeRFRenderer` (TripoSR: radius 0.87, num_samples 128, density_bias -1.0,
    density_activation exp, background white) plus
        bounds: ``box`` (TripoSR) | ``sphere``; step: ``normalized`` (TripoSR) | ``metric``;
        axes: ``triposr`` (TripoSR's frame, with ``model.frame: input_view``) | ``none``.
    The occupancy speed path works as in ``nerf`` (its threshold is on σ, whatever the step).
    """

    def __init__(self, bounds: str = "box", step: str = "normalized", axes: str = "triposr", **kwargs):
        super().__init__(**kwargs)  # the options are NeRFRenderer's (see __signature__ below)
        for name, value, allowed in (("bounds", bounds, ("box", "sphere")), ("step", step, ("normalized", "metric")),
                                     ("axes", axes, ("triposr", "none"))):
            if value not in allowed:
                raise ConfigError(f"triposr_nerf renderer: {name} must be one of {allowed}, got {value!r}")
        self.bounds, self.step, self.axes = bounds, step, axes
        self.register_buffer("axes_matrix", torch.tensor(TRIPOSR_AXES) if axes == "triposr" else torch.eye(3),
                             persistent=False)

    def render_rays(self, field: nn.Module, triplanes: Tensor, origins: Tensor, dirs: Tensor,
                    background: Optional[Sequence[float]] = None, normals: Optional[bool] = None,
                    stratified: Optional[bool] = None, occupancy: Optional[Tensor] = None) -> Dict[str, Tensor]:
        """As :meth:`NeRFRenderer.render_rays` (origins, dirs (B, N, 3) unit directions in the model
        frame -> dict of (B, N, k)), with TripoSR's bounds, step and axes."""
        normals = self.normals if normals is None else normals
        stratified = self.training if stratified is None else stratified
        bg = background_tensor(background, self.background, origins.dtype, origins.device)
        m = self.axes_matrix.to(origins)
        origins, dirs = origins @ m.T, dirs @ m.T  # p -> M p
        intersect = ray_box_intersect if self.bounds == "box" else ray_sphere_intersect
        t_near, t_far, hit = intersect(origins, dirs, self.radius)
        t, delta = sample_along_rays(t_near, t_far, self.num_samples, stratified)  # (B, n, S)
        if self.step == "normalized":
            delta = torch.full_like(delta, 1.0 / self.num_samples)
        out = self._integrate_rays(field, triplanes, origins, dirs, t, delta, hit, occupancy, normals)
        if "normal" in out:  # ∂σ/∂p = Mᵀ ∂σ/∂(Mp): back to the model frame
            out["normal"] = out["normal"] @ m
        return composite_background(out, bg)


#: the option schema (registry / config checks read it): NeRFRenderer's options, then this renderer's
TripoSRNeRFRenderer.__signature__ = inspect.Signature(
    [p for name, p in inspect.signature(NeRFRenderer.__init__).parameters.items() if name != "self"]
    + [inspect.Parameter(n, inspect.Parameter.KEYWORD_ONLY, default=d)
       for n, d in (("bounds", "box"), ("step", "normalized"), ("axes", "triposr"))])


__all__ = ["TRIPOSR_AXES", "TripoSRNeRFRenderer", "ray_box_intersect"]
