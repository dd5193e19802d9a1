"""Issue #11 §2 / §3, no silent wrong result and one clear line per bad input: a non-finite loss
stops training (step and term named, no NaN checkpoint), nothing-to-do runs are refused, config
types and sizes are checked before any work, ``num_frames=-1`` names its key and leaves no
"complete" empty dataset, Ctrl-C prints a real message, and only project errors lose their
traceback."""

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import lightning as L
import pytest
import torch
from omegaconf import OmegaConf
from torch.utils.data import DataLoader, TensorDataset

from moremouse.errors import ConfigError

SMOKE = ["experiment=smoke", "stage2=none", "final_eval=false", "trainer.max_steps=2"]


def cli(command, *args, cwd, cache, timeout=600):
    env = dict(os.environ, MOREMOUSE_CACHE=str(cache), OMP_NUM_THREADS="1")
    env.pop("HYDRA_FULL_ERROR", None)
    cmd = [sys.executable, "-c", f"from moremouse.cli.{command} import main; main()", *args]
    return subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=cwd, timeout=timeout)


def error_lines(r):
    return [ln for ln in r.stderr.splitlines() if ln.startswith("error:")]


def assert_one_line(r, *parts):
    assert r.returncode == 2, r.stderr[-3000:]
    assert "Traceback" not in r.stderr, r.stderr[-3000:]
    (line,) = error_lines(r)
    for part in parts:
        assert part in line, line
    return line


# -- non-finite loss ---------------------------------------------------------------------------

class Toy(L.LightningModule):
    """A linear model whose loss turns NaN from step ``nan_at`` on (or whose learning rate is ``lr``)."""

    def __init__(self, nan_at=None, lr=0.01):
        super().__init__()
        self.lin = torch.nn.Linear(2, 1)
        self.nan_at, self.lr = nan_at, lr

    def training_step(self, batch, batch_idx):
        loss = self.lin(batch[0]).pow(2).mean()
        mse = loss * float("nan") if self.nan_at is not None and self.global_step >= self.nan_at else loss
        self.log("train/mse", mse)
        self.log("train/mask_bce", loss.detach())
        total = mse + 0.0 * loss
        self.log("train/loss", total)
        return total

    def configure_optimizers(self):
        return torch.optim.SGD(self.parameters(), lr=self.lr)

    def train_dataloader(self):
        return DataLoader(TensorDataset(torch.randn(32, 2)), batch_size=2)


def _trainer(tmp_path):
    from moremouse.systems.factory import build_trainer

    cfg = OmegaConf.create({"trainer": {"max_steps": 8, "accelerator": "cpu", "devices": 1, "log_every_n_steps": 1,
                                        "enable_progress_bar": False, "enable_model_summary": False},
                            "checkpoint": {"every_n_steps": 1}, "logger": {}})
    return build_trainer(cfg, str(tmp_path))


def _finite(path):
    state = torch.load(path, weights_only=True)["state_dict"]
    return all(torch.isfinite(v).all() for v in state.values())


def test_nonfinite_loss_stops_naming_step_and_term(tmp_path):
    from moremouse.systems.callbacks import TrainingDivergedError

    with pytest.raises(TrainingDivergedError) as info:
        _trainer(tmp_path).fit(Toy(nan_at=3))
    msg = str(info.value)
    assert "step 3" in msg and "mse=nan" in msg and "mask_bce" not in msg and "\n" not in msg
    ckpts = sorted((tmp_path / "checkpoints").glob("*.ckpt"))
    assert ckpts and all(_finite(p) for p in ckpts)
    assert torch.load(tmp_path / "checkpoints" / "last.ckpt", weights_only=True)["global_step"] == 3
    assert "last.ckpt holds the last finite weights" in msg


def test_infinite_weights_are_never_saved(tmp_path):
    from moremouse.systems.callbacks import TrainingDivergedError

    with pytest.raises(TrainingDivergedError, match="step 0: its optimizer step made the weights non-finite"):
        _trainer(tmp_path).fit(Toy(lr=float("inf")))
    assert not list((tmp_path / "checkpoints").glob("*.ckpt"))  # the step's checkpoint callback never ran


@pytest.mark.slow
def test_train_cli_stops_on_a_nonfinite_loss(tmp_path, shared_cache):
    run = tmp_path / "run"
    r = cli("train", *SMOKE, "optim.lr=1e30", "checkpoint.every_n_steps=1", "trainer.max_steps=4",
            f"hydra.run.dir={run}", cwd=tmp_path, cache=shared_cache)
    line = assert_one_line(r, "training stopped at step", "non-finite")
    # lr 1e30: the first step's weights are huge but finite, the second step's loss is NaN
    assert "training stopped at step 1: non-finite loss (" in line and "mse=nan" in line, line
    assert f"{run / 'checkpoints' / 'last.ckpt'} holds the last finite weights" in line
    ckpts = {p.name: torch.load(p, weights_only=True) for p in (run / "checkpoints").glob("*.ckpt")}
    assert set(ckpts) == {"last.ckpt", "step0000001.ckpt"}
    assert all(c["global_step"] == 1 for c in ckpts.values())
    assert all(_finite(run / "checkpoints" / name) for name in ckpts)


# -- nothing to do -----------------------------------------------------------------------------

@pytest.mark.slow
@pytest.mark.parametrize("override, key", [("eval.max_scenes=0", "eval.max_scenes"),
                                           ("trainer.max_steps=0", "trainer.max_steps")])
def test_train_that_would_do_nothing_is_refused(tmp_path, override, key):
    run = tmp_path / "run"
    r = cli("train", "experiment=smoke", override, f"hydra.run.dir={run}", cwd=tmp_path, cache=tmp_path / "cache")
    assert_one_line(r, f"{key} must be an integer >= 1", "got 0")
    assert not (run / "config.yaml").exists() and not (tmp_path / "cache" / "data").exists()


def test_eval_with_no_scenes_is_refused(tmp_path):
    from moremouse.evaluation import EvalConfig

    with pytest.raises(ConfigError, match="eval.max_scenes must be an integer >= 1"):
        EvalConfig(max_scenes=0)
    r = cli("evaluate", "eval.max_scenes=0", f"out={tmp_path / 'ev'}", f"hydra.run.dir={tmp_path / 'h'}",
            cwd=tmp_path, cache=tmp_path / "cache")
    assert_one_line(r, "eval.max_scenes")
    assert not (tmp_path / "ev").exists()


# -- types and sizes before any work -----------------------------------------------------------

@pytest.mark.slow
@pytest.mark.parametrize("override, expected", [
    ("trainer.max_steps=abc", "trainer.max_steps must be an integer >= 1 (or -1), got 'abc'"),
    ("model.render_resolution=0", "model.render_resolution must be an integer >= 1 and <= 8192, got 0"),
    ("eval.resolution=0", "eval.resolution must be an integer >= 1 and <= 8192 (or null), got 0"),
    ("eval.input_fraction=0", "eval.input_fraction must be a number > 0 and <= 1, got 0"),
    ("optim.lr=inf", "optim.lr must be a number > 0, got inf"),
    ("data.loader.batch_size=2.5", "data.loader.batch_size must be an integer >= 1, got 2.5"),
    # issue #22 items 9-12 and the minor ones: one line naming the key and its range, before any work
    ("trainer.max_steps=-1", "trainer.max_steps=-1 (no step limit) needs trainer.max_epochs >= 1"),
    ("data.generation.resolution=100000000", "data.generation.resolution must be an integer >= 1 and <= 8192, got "
                                             "100000000"),
    ("model.encoder.dim=0", "model.encoder.dim must be an integer >= 1, got 0"),
    ("model.field.width=-8", "model.field.width must be an integer >= 1, got -8"),
    ("model.decoder.num_layers=nan", "model.decoder.num_layers must be an integer >= 1, got nan"),
    ("~model", "stage2.model.renderer.radius: Interpolation key 'model.field.radius' not found"),
    ("+foo.bar=1", "unknown top-level key foo"),
    ("trainer.enable_progress_bar=maybe", "trainer.enable_progress_bar must be true or false (or null), got 'maybe'"),
    ("stage2.trainer.max_steps=-1", "stage2.trainer.max_steps=-1 (no step limit) needs stage2.trainer.max_epochs"),
])
def test_train_checks_types_and_sizes_before_any_work(tmp_path, override, expected):
    run = tmp_path / "run"
    r = cli("train", "experiment=smoke", override, f"hydra.run.dir={run}", cwd=tmp_path, cache=tmp_path / "cache")
    assert_one_line(r, expected)
    assert not (tmp_path / "cache" / "data").exists()  # before the dataset (and long before training)
    assert sorted(p.name for p in run.iterdir()) == ["_hydra.log"]


def test_eval_cli_checks_sizes(tmp_path):
    r = cli("evaluate", "eval.resolution=0", f"out={tmp_path / 'ev'}", f"hydra.run.dir={tmp_path / 'h'}",
            cwd=tmp_path, cache=tmp_path / "cache")
    assert_one_line(r, "eval.resolution must be an integer >= 1")


def test_config_rules():
    from moremouse.utils.config_checks import check_config

    good = {"eval": {"max_scenes": None, "input_size": [64, 64], "input_fraction": 1, "controls": True}}
    check_config(good, ["eval"])
    for bad, key in [({"eval": {"input_size": [64, 0]}}, "eval.input_size"),
                     ({"eval": {"controls": "yes"}}, "eval.controls"),
                     ({"eval": {"hull_step": float("nan")}}, "eval.hull_step"),
                     ({"trainer": {"max_steps": True}}, "trainer.max_steps"),
                     ({"stage2": {"model": {"render_resolution": 0}}}, "stage2.model.render_resolution")]:
        with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
            check_config(bad, ["eval", "train"])
    check_config({"trainer": {"max_steps": -1}}, ["train"])  # Lightning's "no limit"


# -- num_frames=-1 -----------------------------------------------------------------------------

def test_negative_num_frames_names_its_key_and_marks_nothing_complete(tmp_path):
    root = tmp_path / "data"
    r = cli("render", "data.generation.num_frames=-1", f"data.root={root}", "progress=false",
            f"hydra.run.dir={tmp_path / 'run'}", cwd=tmp_path, cache=tmp_path / "cache")
    assert_one_line(r, "data.generation.num_frames must be an integer >= 3", "got -1")
    assert not (root / "manifest.json").exists()


def test_plans_without_scenes_are_refused():
    from moremouse.data.plan import plan_scenes

    gen = {"num_frames": 12, "seed": 0, "train": {"max_frames": 2, "sets_per_frame": 1}, "eval": {"max_frames": 2}}
    assert plan_scenes(gen)["train"] and plan_scenes(gen)["eval"]
    with pytest.raises(ConfigError, match="num_frames"):
        plan_scenes({**gen, "num_frames": -1})
    with pytest.raises(ConfigError, match="sets_per_frame"):
        plan_scenes({**gen, "train": {"max_frames": 2, "sets_per_frame": 0}})


# -- the CLI wrapper: interrupts, user errors, bugs --------------------------------------------

def _wrapped(tmp_path, body):
    """Run ``body`` (the command function's code) through ``hydra_entry`` in a fresh process."""
    code = ("import os, signal, sys\n"
            # a test run launched in the background (nohup ... &) inherits SIGINT ignored; a user's shell does not
            "signal.signal(signal.SIGINT, signal.default_int_handler)\n"
            "from moremouse.cli._hydra import hydra_entry\n"
            "from moremouse.errors import ConfigError\n\n"
            "def fn(cfg):\n" + textwrap.indent(textwrap.dedent(body), "    ") + "\n\n"
            "hydra_entry('render')(fn)()\n")
    env = dict(os.environ, OMP_NUM_THREADS="1")
    env.pop("HYDRA_FULL_ERROR", None)
    return subprocess.run([sys.executable, "-c", code, f"hydra.run.dir={tmp_path / 'run'}"], capture_output=True,
                          text=True, env=env, timeout=120)


def test_interrupt_prints_a_message(tmp_path):
    r = _wrapped(tmp_path, "os.kill(os.getpid(), signal.SIGINT)\nimport time; time.sleep(5)")
    assert r.returncode == 130, r.stderr[-2000:]
    assert error_lines(r) == ["error: interrupted (Ctrl-C)"]
    assert "Traceback" not in r.stderr


def test_user_error_is_one_line_and_bug_keeps_its_traceback(tmp_path):
    r = _wrapped(tmp_path, "raise ConfigError('data.x must be 1, got 2')")
    assert r.returncode == 2 and r.stderr.strip().splitlines()[-1] == "error: data.x must be 1, got 2"
    assert "Traceback" not in r.stderr
    r = _wrapped(tmp_path, "import numpy as np; np.zeros(2).reshape(3)")  # a ValueError from a bug
    assert r.returncode == 1 and "Traceback" in r.stderr and "cannot reshape" in r.stderr
    assert not error_lines(r)


def test_commands_still_record_their_config(tmp_path):
    r = _wrapped(tmp_path, "pass")
    assert r.returncode == 0, r.stderr[-2000:]
    hydra_dir = tmp_path / "run" / ".hydra"
    assert sorted(p.name for p in hydra_dir.iterdir()) == ["config.yaml", "hydra.yaml", "overrides.yaml"]
    assert "task_name: render" in (hydra_dir / "config.yaml").read_text()


EXPERIMENTS = sorted(p.stem for p in (Path(__file__).resolve().parents[1] / "configs" / "experiment").glob("*.yaml"))


@pytest.mark.parametrize("config, overrides, groups", [
    *[("train", [f"experiment={e}"], ("train", "data", "eval")) for e in EXPERIMENTS],
    ("eval", [], ("data", "eval")), ("render", [], ("data", "render")), ("render", ["data=paper"], ("data", "render")),
])
def test_shipped_configs_pass_the_checks(config, overrides, groups):
    from hydra import compose, initialize_config_module

    from moremouse.utils.config_checks import check_config

    with initialize_config_module(config_module="moremouse.configs", version_base="1.3"):
        cfg = compose(config_name=config, overrides=overrides)
    check_config(cfg, groups)


# -- issue #22: embed and fit-mesh check their values before any work -----------------------------------

@pytest.mark.parametrize("override, expected", [("dim=0", "dim must be an integer >= 1, got 0"),
                                                ("block=-3", "block must be an integer >= 1, got -3"),
                                                ("geodesic.t_coef=nan", "geodesic.t_coef must be a number > 0")])
def test_embed_checks_values_before_any_work(tmp_path, monkeypatch, override, expected):
    from hydra import compose, initialize_config_module

    import moremouse.embedding as embedding
    from moremouse.cli.embed import run

    monkeypatch.setattr(embedding, "cached_embedding", lambda *a, **k: pytest.fail("the embedding ran"))
    with initialize_config_module("moremouse.configs", version_base="1.3"):
        cfg = compose("embed", overrides=[f"out={tmp_path / 'e.npz'}", override,
                                          f"paths.cache_dir={tmp_path / 'cache'}"])
    with pytest.raises(ConfigError) as info:
        run(cfg)
    assert expected in str(info.value)
    assert not (tmp_path / "e.npz").exists() and not (tmp_path / "cache").exists()


def test_fit_mesh_warns_about_a_target_in_other_units(tmp_path, capsys):
    from moremouse.cli.fit_mesh import _check_scale
    from moremouse.registry import build

    body = build("body", "procedural", resolution=2.8)
    v = body.rest_vertices.numpy()
    paths, meshes = ["ok.obj", "huge.obj"], [(v, None), (v * 1e30, None)]
    assert _check_scale(body, paths, meshes, 1.0) == pytest.approx(169.45, abs=1)
    err = capsys.readouterr().err
    assert "ok.obj" not in err
    (line,) = [ln for ln in err.splitlines() if ln.startswith("warning:")]
    assert "huge.obj spans 1.69e+32 mm at mm_per_unit=1" in line and "check mm_per_unit" in line
    _check_scale(body, ["scene.obj"], [(v / 180.0, None)], 1.0)  # dense-view units given as mm
    assert "scene.obj spans 0.941 mm" in capsys.readouterr().err
