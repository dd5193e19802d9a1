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


#: console module -> (its task_name, a key only its composed config has)
MAINS = {"train": ("train", "stage2"), "capture": ("capture", "arena_center"), "embed": ("embed", "geodesic"),
         "render": ("render", "preview_scenes"), "evaluate": ("eval", "methods"), "eval_real": ("eval_real", "real"),
         "reconstruct": ("reconstruct", "segmenter"), "export_eval": ("export_eval", "data_root"),
         "fit_mesh": ("fit_mesh", "mesh")}


@pytest.mark.parametrize("module", sorted(MAINS))
def test_mains_find_configs_outside_repo(installed, tmp_path, module):
    env = dict(os.environ, PYTHONPATH=str(installed))
    code = (f"import sys, moremouse; assert moremouse.__file__.startswith({str(installed)!r}), moremouse.__file__; "
            f"from moremouse.cli.{module} import main; sys.argv = ['x', '--cfg', 'job']; main()")
    r = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, env=env)
    assert r.returncode == 0, r.stderr[-3000:]
    import yaml

    cfg = yaml.safe_load(r.stdout)
    task, key = MAINS[module]
    assert cfg["task_name"] == task and key in cfg, sorted(cfg)


def test_wheel_contains_experiments(installed):
    exp = installed / "moremouse" / "configs" / "experiment"
    names = {p.stem for p in exp.glob("*.yaml")}
    assert {"full", "no_embedding", "smoke"} <= names


def test_wheel_ships_the_released_weights(installed):
    """moremouse-reconstruct's default checkpoint is package data: a non-editable install has the
    weights and their card, with the card's hash."""
    import json

    released = installed / "moremouse" / "weights" / "released"
    card = json.loads((released / "moremouse_tiny.json").read_text())
    from moremouse.weights import sha256

    assert sha256(released / card["file"]) == card["sha256"]
