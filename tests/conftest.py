"""Shared fixtures: the real-asset skip (the ``assets`` marker), small thread count for the 2-core CI.

Tests that need the real assets (``../shared/assets``, or ``$MOREMOUSE_ASSETS``; see
:func:`moremouse.utils.paths.assets_dir`) say so in one way: the ``assets`` marker, optionally
with the paths below the asset folder they read::

    @pytest.mark.assets("real/markerless_mouse_1/cameras.json")
    def test_x(assets_root): ...

Asking for the ``assets_root`` fixture applies the marker. :func:`pytest_runtest_setup` skips a
marked test, before any of its fixtures run, with one reason naming what is missing.
"""

from __future__ import annotations

import os
from pathlib import Path
import subprocess
import sys

import pytest
import torch

torch.set_num_threads(max(1, min(2, os.cpu_count() or 1)))


@pytest.fixture(scope="module")
def one_thread():
    """One torch thread for a module of many small ops: OpenMP spin-waits on a shared, loaded
    2-core box cost more than they gain. Use with ``pytestmark = pytest.mark.usefixtures("one_thread")``."""
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


ASSETS_HINT = "set MOREMOUSE_ASSETS or provide ../shared/assets"


def missing_assets(item) -> list:
    """What an item's ``assets`` markers need that is not there: [] when all is present, else
    the absent paths (the asset folder itself when there is none)."""
    from moremouse.utils.paths import assets_dir

    root = assets_dir()
    if root is None:
        return ["the real-asset folder"]
    needed = [str(rel) for mark in item.iter_markers("assets") for rel in mark.args]
    return [rel for rel in dict.fromkeys(needed) if not (root / rel).exists()]


def pytest_collection_modifyitems(config, items):
    """A test that asks for the asset folder (``assets_root``, directly or through its fixtures)
    needs the assets: it gets the ``assets`` marker, so ``-m "not assets"`` deselects it too."""
    for item in items:
        if "assets_root" in getattr(item, "fixturenames", ()) and item.get_closest_marker("assets") is None:
            item.add_marker(pytest.mark.assets)


@pytest.hookimpl(tryfirst=True)
def pytest_runtest_setup(item):
    """The one asset skip: a test marked ``assets`` is skipped when the asset folder, or a path
    its markers name, is absent."""
    if item.get_closest_marker("assets") is None:
        return
    missing = missing_assets(item)
    if missing:
        pytest.skip(f"needs real assets: {', '.join(missing)} not found ({ASSETS_HINT})")


@pytest.fixture(scope="session")
def assets_root():
    """The real-asset folder (tests asking for it are marked ``assets`` and skipped without it)."""
    from moremouse.utils.paths import assets_dir

    root = assets_dir()
    assert root is not None, "assets_root outside an assets-marked test"
    return root


def pip_install_target(src, target, what: str):
    """``pip install --no-deps --target target src`` (no network needed); fail the test with pip's stderr."""
    r = subprocess.run([sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--no-build-isolation",
                        "--target", str(target), str(src)], capture_output=True, text=True)
    if r.returncode != 0:
        pytest.fail(f"{what} failed:\n{r.stderr[-3000:]}")
    return target


@pytest.fixture(scope="session")
def shared_cache(tmp_path_factory):
    """One moremouse cache (body meshes, embeddings, dense-view data) for the CLI integration
    tests, so the smoke dataset and the procedural mouse's embedding are computed once."""
    return tmp_path_factory.mktemp("moremouse_cache")


@pytest.fixture(autouse=True)
def _seed_everything():
    """Every test starts from the same RNG state, so a random draw cannot make a test flaky."""
    import random

    import numpy as np

    random.seed(0)
    np.random.seed(0)
    torch.manual_seed(0)


def static_body(vertices, faces):
    """A BodyModel holding one fixed mesh (every pose gives the rest mesh), for code that only
    needs a body's mesh (embeddings, cache keys)."""
    from moremouse.body.base import BodyModel, BodyOutput

    class StaticMesh(BodyModel):
        def __init__(self):
            super().__init__()
            self.register_buffer("rest_vertices", torch.as_tensor(vertices, dtype=torch.float32))
            self.register_buffer("faces", torch.as_tensor(faces, dtype=torch.long))

        def forward(self, params):
            v = self.rest_vertices.expand(params.batch_size, -1, -1)
            return BodyOutput(v, v[:, :0], v[:, :0], v.new_zeros(params.batch_size, 0, 4, 4))

    return StaticMesh()


@pytest.fixture(scope="module")
def ball_root(tmp_path_factory):
    """A tiny dense-view dataset of a coloured ball (fast, no body render): 32 px, 3 train frames
    x 2 sets x 4 views, 2 eval frames x 4 orthogonal views."""
    from moremouse.data.generate import DenseViewGenerator
    from test_data_fakes import BallSource, tiny_generation

    root = tmp_path_factory.mktemp("dv") / "ds"
    gen = DenseViewGenerator(tiny_generation(), {"name": "procedural"}, {"name": "synthetic", "seed": 0}, root,
                             source=BallSource())
    assert gen.run(progress=False)["complete"]
    return root


@pytest.fixture(scope="session")
def default_data_root(shared_cache):
    """The embedded default's dense-view set (``experiment=full``: procedural mouse, data=tiny),
    generated once into the shared test cache (about 40 s on 2 cores, with the body's embedding)."""
    from unittest import mock

    from hydra import compose, initialize_config_dir

    from moremouse.configs import register_resolvers
    from moremouse.data.datamodule import DenseViewDataModule

    register_resolvers()
    configs = Path(__file__).resolve().parents[1] / "src" / "moremouse" / "configs"
    with mock.patch.dict(os.environ, {"MOREMOUSE_CACHE": str(shared_cache)}):
        with initialize_config_dir(str(configs), version_base=None):
            cfg = compose("train", overrides=["experiment=full", f"paths.cache_dir={shared_cache}"])
        dm = DenseViewDataModule.from_config(cfg, progress=False)
        dm.prepare_data()
    return dm.root
