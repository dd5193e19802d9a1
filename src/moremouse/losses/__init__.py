"""Reconstruction losses (registry kind ``loss``) and their weighted combination."""

from .composite import CompositeLoss
from .lpips_net import LpipsHandle, LpipsUnavailable, get_lpips, lpips_or_reason
from .perceptual import LPIPSLoss, SSIMLoss
from .regularisers import Regulariser
from .terms import DepthLoss, MaskBCELoss, MSELoss, OpacityEntropyLoss, SmoothL1Loss, SurfaceColorLoss

__all__ = ["CompositeLoss", "LpipsHandle", "LpipsUnavailable", "get_lpips", "lpips_or_reason", "LPIPSLoss", "SSIMLoss",
           "DepthLoss", "MaskBCELoss", "MSELoss", "OpacityEntropyLoss", "SmoothL1Loss", "SurfaceColorLoss",
           "Regulariser"]
