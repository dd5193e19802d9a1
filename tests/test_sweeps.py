"""Every experiment file composes; the paper configs instantiate with the paper's shapes."""

from pathlib import Path

import pytest
from hydra import compose, initialize_config_module
from omegaconf import OmegaConf

EXPERIMENTS = sorted(p.stem for p in (Path(__file__).resolve().parents[1] / "configs" / "experiment").glob("*.yaml"))


def _compose(overrides):
    with initialize_config_module(config_module="moremouse.configs", version_base="1.3"):
        return compose(config_name="train", overrides=overrides, return_hydra_config=True)


def _resolve(cfg):
    # ${hydra:runtime.output_dir} only exists inside a Hydra run: point paths at a fixed folder
    cfg.paths.output_dir = "/tmp/moremouse-sweep"
    OmegaConf.resolve(cfg)
    return cfg


def _all_keys(node):
    if isinstance(node, dict):
        return set(node) | set().union(*(_all_keys(v) for v in node.values()))
    if isinstance(node, list):
        return set().union(*(_all_keys(v) for v in node)) if node else set()
    return set()


@pytest.mark.parametrize("experiment", EXPERIMENTS)
def test_experiment_composes(experiment):
    cfg = _compose([f"experiment={experiment}"])
    assert cfg.experiment_name == experiment
    for key in ("body", "data", "model", "loss", "optim", "trainer", "logger", "paths", "eval"):
        assert key in cfg, key
    cfg = _resolve(cfg)
    ours = {k: v for k, v in OmegaConf.to_container(cfg).items() if k != "hydra"}  # Hydra's launcher uses _target_
    assert "_target_" not in _all_keys(ours)


def test_ablation_pair_differs_only_in_embedding():
    full = _resolve(_compose(["experiment=full"]))
    ablation = _resolve(_compose(["experiment=no_embedding"]))
    assert full.model.field.embedding_channels == 3 and ablation.model.field.embedding_channels == 0
    assert "embedding" in full.loss.terms.mse.channels
    assert "embedding" not in ablation.loss.terms.mse.channels
    assert full.data == ablation.data and full.optim == ablation.optim
    assert {k: v.weight for k, v in full.loss.terms.items()} == {k: v.weight for k, v in ablation.loss.terms.items()}
    full.model.field.embedding_channels = 0
    assert full.model == ablation.model


def test_paper_config_shapes():
    cfg = _resolve(_compose(["experiment=paper_full"]))
    assert cfg.model.encoder.name == "dinov2"
    assert cfg.model.decoder.plane_size == 64 and cfg.model.decoder.channels == 512
    assert cfg.model.decoder.num_layers == 12
    assert cfg.model.renderer.num_samples == 128 and cfg.model.renderer.radius == 0.87
    assert cfg.optim.lr == 1.0e-5 and cfg.optim.warmup_steps == 3000
    lw = {k: v.weight for k, v in cfg.loss.terms.items()}
    assert lw == {"mse": 1.0, "lpips": 1.0, "mask_bce": 0.3, "smooth_l1": 0.2, "depth": 0.2}
    assert cfg.trainer.strategy == "ddp"
    assert cfg.body.name == "mammal"


def test_paper_system_instantiates_with_paper_shapes():
    """Build the paper-scale LightningModule with its whole objective (random-init encoder; the
    LPIPS trunk explicitly random since the ImageNet weights are not available offline) and check
    its parameter shapes (the reduced-resolution paper forward runs in tests/test_models*.py)."""
    from moremouse.registry import build

    cfg = _resolve(_compose(["experiment=paper_full", "model.encoder.pretrained=null",
                             "loss.terms.lpips.allow_random_trunk=true"]))
    system = build("system", cfg.system, model=cfg.model, loss=cfg.loss, optim=cfg.optim)
    counts = system.net.num_parameters()
    assert counts["encoder"] > 80e6  # dinov2-base: ~86M
    assert counts["total"] > counts["encoder"] + 30e6  # 12-layer 512-wide triplane transformer
    assert tuple(system.net.decoder.tokens.shape) == (1, 3 * 64 * 64, 512)  # triplane tokens 3x64x64, 512 ch
    assert system.net.decoder.out_channels == 80
    assert set(system.criterion.terms) == {"mse", "lpips", "mask_bce", "smooth_l1", "depth"}
    assert system.patch_size == 64 and system.rays_per_view is None  # LPIPS trains on random crops
