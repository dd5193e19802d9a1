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

    return pip_install_target(ROOT / "plugins" / "moremouse-example-plugin", tmp_path_factory.mktemp("site"),
                              "pip install of the example plugin")


def _env(extra):
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(extra), env.get("PYTHONPATH", "")])
    return env


def _run_with_plugin(code: str, site) -> None:
    """Run ``code`` in a fresh interpreter that sees the installed plug-in; it must exit 0."""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=_env(site))
    assert out.returncode == 0, out.stderr[-2000:]


def test_plugin_listed(plugin_site):
    out = subprocess.run([sys.executable, "-m", "moremouse.cli.list_components", "rig"], capture_output=True,
                         text=True, env=_env(plugin_site), check=True).stdout
    assert "ring\tplugin:moremouse-example-plugin" in out
    assert "sphere\tbuiltin" in out
    out = subprocess.run([sys.executable, "-m", "moremouse.cli.list_components", "baseline"], capture_output=True,
                         text=True, env=_env(plugin_site), check=True).stdout
    assert "ellipsoid\tplugin:moremouse-example-plugin" in out and "template\tbuiltin" in out


def test_plugin_component_builds(plugin_site):
    code = ("from moremouse.registry import build; c = build('rig', 'ring', num_views=5, resolution=16); "
            "import torch; z = c.world_to_camera(torch.zeros(1, 3))[:, 0, 2]; "
            "assert len(c) == 5 and torch.allclose(z, torch.full((5,), 2.22)), z; print('ok')")
    _run_with_plugin(code, plugin_site)


def test_plugin_baseline_predicts(plugin_site):
    """The plug-in baseline runs through the same interface moremouse-eval uses."""
    code = ("import torch; from moremouse.registry import build; from moremouse.cameras import orthogonal_eval_rig; "
            "m = build('baseline', 'ellipsoid'); img = torch.ones(32, 32, 3); mask = torch.zeros(32, 32, 1); "
            "mask[8:24, 8:24] = 1; img[8:24, 8:24] = 0.1; out = m.predict(img, mask, orthogonal_eval_rig(resolution=32)); "
            "assert out['rgb'].shape == (4, 32, 32, 3) and out['mask'].shape == (4, 32, 32, 1); "
            "fg = out['mask'][..., 0] > 0.999; assert fg.any() and torch.allclose(out['rgb'][fg], torch.tensor(0.1), atol=1e-4); "
            "print('ok')")
    _run_with_plugin(code, plugin_site)


def test_plugin_rig_is_usable_by_key_in_the_dataset_config(plugin_site):
    """The plug-in's ``ring`` rig was listed but could not be used: ``data.generation.train.rig``."""
    code = ("from moremouse.data.plan import SceneSpec, scene_cameras; from moremouse.registry import REGISTRY; "
            "gen = {'resolution': 16, 'radius': 2.22, 'fov_deg': 29.86, 'eval': {}, "
            "'train': {'views_per_scene': 6, 'rig': {'name': 'ring', 'elevation_deg': 30.0}}}; "
            "c = scene_cameras(gen, SceneSpec('k', 'train', 0, 0, 3)); "
            "assert c.names == [f'ring{i}' for i in range(6)] and c.width == 16, c.names; "
            "assert not REGISTRY.plugin_failures, REGISTRY.plugin_failures; "
            "from moremouse.baselines import ReconstructionMethod; "
            "assert issubclass(REGISTRY.find('baseline', 'ellipsoid'), ReconstructionMethod); print('ok')")
    _run_with_plugin(code, plugin_site)
