"""Shared fixtures: real-asset lookup (skip when absent), small thread count for the 2-core CI."""

from __future__ import annotations

import os

import pytest
import torch

torch.set_num_threads(max(1, min(2, os.cpu_count() or 1)))


@pytest.fixture(scope="session")
def assets_root():
    from moremouse.utils.paths import assets_dir

    root = assets_dir()
    if root is None:
        pytest.skip("real assets not found (set MOREMOUSE_ASSETS or provide ../shared/assets)")
    return root


def require_asset(rel: str):
    """Path of an asset or skip the calling test with a reason."""
    from moremouse.utils.paths import assets_dir

    root = assets_dir()
    if root is None or not (root / rel).exists():
        pytest.skip(f"asset {rel} not available (set MOREMOUSE_ASSETS)")
    return root / rel
