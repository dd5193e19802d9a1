"""The example plug-in package installs and shows up in moremouse-list with its origin."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def plugin_site(tmp_path_factory):
    from conftest import pip_install_target

    return pip_install_target(ROOT / "plugins" / "moremouse-ring-rig", tmp_path_factory.mktemp("site"),
                              "pip install of the example plugin")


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
