"""The example plug-in package installs and shows up in moremouse-list with its origin."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def plugin_site(tmp_path_factory):
    target = tmp_path_factory.mktemp("site")
    r = subprocess.run([sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--no-build-isolation",
                        "--target", str(target), str(ROOT / "plugins" / "moremouse-ring-rig")],
                       capture_output=True, text=True)
    if r.returncode != 0:
        pytest.fail(f"pip install of the example plugin failed:\n{r.stderr[-2000:]}")
    return target


def _env(extra):
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(extra), env.get("PYTHONPATH", "")])
    return env


def test_plugin_listed(plugin_site):
    out = subprocess.run([sys.executable, "-m", "moremouse.cli.list_components", "rig"], capture_output=True,
                         text=True, env=_env(plugin_site), check=True).stdout
    assert "ring\tplugin:moremouse-ring-rig" in out
    assert "sphere\tbuiltin" in out


def test_plugin_component_builds(plugin_site):
    code = ("from moremouse.registry import build; c = build('rig', 'ring', num_views=5, resolution=16); "
            "import torch; z = c.world_to_camera(torch.zeros(1, 3))[:, 0, 2]; "
            "assert len(c) == 5 and torch.allclose(z, torch.full((5,), 2.22)), z; print('ok')")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=_env(plugin_site))
    assert out.returncode == 0, out.stderr
