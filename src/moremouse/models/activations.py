"""Activations for density fields."""

from __future__ import annotations

import torch
from torch import Tensor

from ..errors import ConfigError

#: exp() input above which the backward pass stops growing (gradient = exp(TRUNC_EXP_MAX)).
TRUNC_EXP_MAX = 15.0


class _TruncExp(torch.autograd.Function):
    """exp(x) whose gradient uses exp(min(x, TRUNC_EXP_MAX)).

    Raw densities can be large early in training; a plain exp's gradient then explodes and one
    step can destroy the field. The forward value is untouched so rendering stays exact."""

    @staticmethod
    def forward(ctx, x: Tensor) -> Tensor:  # type: ignore[override]
        ctx.save_for_backward(x)
        return torch.exp(x)

    @staticmethod
    def backward(ctx, grad: Tensor) -> Tensor:  # type: ignore[override]
        (x,) = ctx.saved_tensors
        return grad * torch.exp(x.clamp(max=TRUNC_EXP_MAX))


def trunc_exp(x: Tensor) -> Tensor:
    """exp with a clamped gradient (see :class:`_TruncExp`); computed in float32 under autocast."""
    if x.dtype in (torch.float16, torch.bfloat16):
        return _TruncExp.apply(x.float())
    return _TruncExp.apply(x)


DENSITY_ACTIVATIONS = {
    "trunc_exp": trunc_exp,
    "exp": torch.exp,
    "softplus": torch.nn.functional.softplus,
    "relu": torch.relu,
}


def density_activation(name: str):
    """Look up a density activation by name (``trunc_exp``, ``exp``, ``softplus``, ``relu``)."""
    if name not in DENSITY_ACTIVATIONS:
        raise ConfigError(f"unknown density activation {name!r}; choose one of {sorted(DENSITY_ACTIVATIONS)}")
    return DENSITY_ACTIVATIONS[name]
