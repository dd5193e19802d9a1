"""A non-editable install ships the Hydra config tree: the mains compose configs from any cwd."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    from conftest import pip_install_target

    return pip_install_target(ROOT, tmp_path_factory.mktemp("wheel_site"), "non-editable pip install")


@pytest.mark.parametrize("module", ["train", "capture", "embed", "render", "evaluate", "eval_real"])
def test_mains_find_configs_outside_repo(installed, tmp_path, module):
    env = dict(os.environ, PYTHONPATH=str(installed))
    code = (f"import sys, moremouse; assert moremouse.__file__.startswith({str(installed)!r}), moremouse.__file__; "
            f"from moremouse.cli.{module} import main; sys.argv = ['x', '--cfg', 'job']; main()")
    r = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, env=env)
    assert r.returncode == 0, r.stderr[-3000:]
    assert "paths:" in r.stdout or "body:" in r.stdout


def test_wheel_contains_experiments(installed):
    exp = installed / "moremouse" / "configs" / "experiment"
    names = {p.stem for p in exp.glob("*.yaml")}
    assert {"full", "no_embedding", "smoke"} <= names
