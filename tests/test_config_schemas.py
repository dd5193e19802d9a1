"""Issue #11 §5, typed configs: every fixed node refuses keys its schema does not list (a misspelt
``optim``, ``data`` or ``loader`` key in an experiment file used to be silently ignored), component
nodes refuse options their constructor does not take, ``trainer`` keys are Trainer arguments, and
train and eval share one ``eval`` group; ``ckpt_path`` is the checkpoint key of every command."""

import dataclasses

import pytest
from hydra import compose, initialize_config_module

from moremouse.errors import ConfigError
from moremouse.utils.config_checks import SCHEMAS, check_config


def _compose(config, overrides=()):
    with initialize_config_module(config_module="moremouse.configs", version_base="1.3"):
        return compose(config_name=config, overrides=list(overrides))


def test_model_schema_is_the_reconstructors():
    from moremouse.models.reconstructor import HINT_KEYS

    assert set(SCHEMAS["model"]) == {"encoder", "decoder", "field", "renderer", *HINT_KEYS}


def test_eval_schema_is_the_eval_config():
    from moremouse.evaluation.runner import EvalConfig

    assert set(SCHEMAS["eval"]) == {f.name for f in dataclasses.fields(EvalConfig)}
    with pytest.raises(ConfigError, match="unknown keys"):
        EvalConfig.from_any({"max_scene": 3})


@pytest.mark.parametrize("override, message", [
    ("+optim.lrr=1", "optim: unknown key lrr; known: betas"),
    ("+data.loader.batchsize=2", "data.loader: unknown key batchsize; known: batch_size"),
    ("+data.genration={}", "data: unknown key genration"),
    ("+data.generation.train.view_per_scene=4", "data.generation.train: unknown key view_per_scene"),
    ("+data.sample.input_fractio=0.5", "data.sample: unknown key input_fractio"),
    ("+data.engine.device=2", "data.engine: unknown key device"),
    ("+checkpoint.every=3", "checkpoint: unknown key every"),
    ("+eval.max_scene=3", "eval: unknown key max_scene"),
    ("+stage2.optim.lrr=1", "stage2.optim: unknown key lrr"),
    ("+loss.term={}", "loss: unknown key term; known: terms"),
    ("+model.render_resolutoin=3", "model: unknown key render_resolutoin; known: decoder"),
    ("+model.field.widht=3", "model.field: unknown key widht; known: "),
    ("+model.encoder.pretraind=x", "model.encoder: unknown key pretraind; known: "),
    ("+stage2.model.renderer.grid_res=3", "stage2.model.renderer: unknown key grid_res; known: "),
    ("+loss.terms.mse.channel=[rgb]", "loss.terms.mse: unknown key channel; known: channels, name, weight"),
    ("+stage2.loss.terms.sdf_sign.kee=x", "stage2.loss.terms.sdf_sign: unknown key kee; known: key, name, weight"),
    ("+trainer.max_step=3", "trainer: unknown key max_step; known: "),
    ("+trainer.logger=false", "trainer.logger cannot be set: logger=csv"),
    ("+data.generation.renderer.soft_sigmaa=1", "data.generation.renderer: unknown key soft_sigmaa; known: "),
    ("+data.generation.source.centre=origin", "data.generation.source: unknown key centre; known: background"),
])
def test_unknown_keys_are_refused_in_every_group(override, message):
    cfg = _compose("train", ["experiment=smoke", override])
    with pytest.raises(ConfigError) as ei:
        check_config(cfg, ("train", "data", "eval"))
    assert message in str(ei.value) and "\n" not in str(ei.value)


def test_component_schema_names_its_options_not_the_passed_ones():
    cfg = _compose("render", ["+data.generation.source.centre=origin"])
    with pytest.raises(ConfigError) as ei:
        check_config(cfg, ("data", "render"))
    assert "poses" not in str(ei.value) and "center" in str(ei.value)


def test_train_and_eval_share_one_eval_group():
    from omegaconf import OmegaConf

    train, ev = _compose("train"), _compose("eval")
    t, e = OmegaConf.to_container(train.eval, resolve=True), OmegaConf.to_container(ev.eval, resolve=True)
    assert set(t) == set(e) == set(SCHEMAS["eval"])
    assert {k: v for k, v in t.items() if k != "control_methods"} == {k: v for k, v in e.items()
                                                                     if k != "control_methods"}
    # each command's own choice: the final model and retrieval in moremouse-train, every image reader in moremouse-eval
    assert t["control_methods"] == ["moremouse", "retrieval"] and e["control_methods"] is None
    from pathlib import Path

    import yaml

    root = Path(__file__).resolve().parents[1] / "src" / "moremouse" / "configs"
    for name in ("train", "eval"):  # no inline copies left
        assert "eval" not in yaml.safe_load((root / f"{name}.yaml").read_text())
    assert (root / "eval" / "default.yaml").is_file()


@pytest.mark.parametrize("config", ["eval", "eval_real"])
def test_ckpt_path_is_the_checkpoint_key(config):
    cfg = _compose(config)
    assert "ckpt_path" in cfg and cfg.ckpt_path is None and cfg.ckpt is None  # ckpt: the deprecated alias


def test_ckpt_alias_is_deprecated_and_must_agree(capsys):
    from omegaconf import OmegaConf

    from moremouse.cli._hydra import resolve_ckpt

    assert resolve_ckpt(OmegaConf.create({"ckpt_path": "a.ckpt", "ckpt": None})) == "a.ckpt"
    assert "deprecated" not in capsys.readouterr().err
    assert resolve_ckpt(OmegaConf.create({"ckpt_path": None, "ckpt": "b.ckpt"})) == "b.ckpt"
    assert "warning: ckpt= is deprecated, use ckpt_path=b.ckpt" in capsys.readouterr().err
    with pytest.raises(ConfigError, match="disagree"):
        resolve_ckpt(OmegaConf.create({"ckpt_path": "a.ckpt", "ckpt": "b.ckpt"}))
    assert resolve_ckpt(OmegaConf.create({"ckpt_path": None}), required=False) is None
    with pytest.raises(ConfigError, match="give ckpt_path=PATH"):
        resolve_ckpt(OmegaConf.create({}))


@pytest.mark.slow
def test_train_cli_refuses_a_misspelt_key_before_any_work(tmp_path):
    import os
    import subprocess
    import sys

    run = tmp_path / "run"
    env = dict(os.environ, MOREMOUSE_CACHE=str(tmp_path / "cache"), OMP_NUM_THREADS="1")
    env.pop("HYDRA_FULL_ERROR", None)
    r = subprocess.run([sys.executable, "-c", "from moremouse.cli.train import main; main()", "experiment=smoke",
                        "+data.loader.batchsize=2", f"hydra.run.dir={run}"], capture_output=True, text=True, env=env,
                       cwd=tmp_path, timeout=600)
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr[-3000:]
    (line,) = [ln for ln in r.stderr.splitlines() if ln.startswith("error:")]
    assert "data.loader: unknown key batchsize; known: batch_size" in line
    assert not (tmp_path / "cache" / "data").exists()
