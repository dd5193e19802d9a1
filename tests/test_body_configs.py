from pathlib import Path

import pytest
from omegaconf import OmegaConf

import moremouse
from moremouse.registry import build_from_cfg

CFG = Path(moremouse.__file__).parent / "configs"


@pytest.mark.parametrize("name", ["procedural", "mammal", "google"])
def test_body_configs_name_registered_keys(name):
    cfg = OmegaConf.load(CFG / "body" / f"{name}.yaml")
    assert cfg.name == name and "_target_" not in cfg
    from moremouse.registry import find

    find("body", cfg.name)


def test_pose_prior_config_builds(tmp_path, monkeypatch):
    monkeypatch.setenv("MOREMOUSE_CACHE", str(tmp_path))
    body = build_from_cfg("body", OmegaConf.load(CFG / "body" / "procedural.yaml"))
    cfg = OmegaConf.load(CFG / "pose_prior" / "default.yaml")
    assert cfg.fps == 100
    prior = build_from_cfg("pose_prior", cfg, body=body)
    assert prior.sample_sequence(20).theta.shape == (20, body.num_joints, 3)
