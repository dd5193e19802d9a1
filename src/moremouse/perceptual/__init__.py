"""Perceptual networks shared by the training losses and the evaluation metrics (LPIPS)."""

from .lpips_net import (STATUS_IMAGENET, STATUS_RANDOM, TRUNK_ENV, TRUNK_FILE, LpipsHandle, LpipsUnavailable,
                        default_trunk_path, find_trunk, get_lpips, lpips_or_reason)

__all__ = ["LpipsHandle", "LpipsUnavailable", "get_lpips", "lpips_or_reason", "find_trunk", "default_trunk_path",
           "STATUS_IMAGENET", "STATUS_RANDOM", "TRUNK_ENV", "TRUNK_FILE"]
