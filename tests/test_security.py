"""Downloaded files never run code (issue #11 §4): MAMMAL pickles through a restricted unpickler,
torch files with ``weights_only=True`` only, npz without pickles, configs that cannot name code."""

import ast
import os
import pickle
from pathlib import Path

import numpy as np
import pytest
import torch

from moremouse.errors import MoReMouseError
from moremouse.utils.safe_pickle import UnsafePickleError, load_pickle

SRC = Path(__file__).resolve().parents[1] / "src" / "moremouse"


class RunsShell:
    """Unpickling this calls ``os.system(command)``."""

    def __init__(self, command):
        self.command = command

    def __reduce__(self):
        return os.system, (self.command,)


def _crafted(path: Path, marker: Path, wrap=lambda x: x, protocol=pickle.HIGHEST_PROTOCOL) -> Path:
    with open(path, "wb") as fh:
        pickle.dump(wrap(RunsShell(f"touch {marker}")), fh, protocol=protocol)
    return path


@pytest.mark.parametrize("protocol", [2, 4, 5])
@pytest.mark.parametrize("wrap", [lambda x: x, lambda x: [np.eye(3), x], lambda x: {"vertices": x}])
def test_crafted_pickle_is_refused_and_never_runs(tmp_path, protocol, wrap):
    marker = tmp_path / "pwned"
    bad = _crafted(tmp_path / "init_joint_trans.pkl", marker, wrap, protocol)
    with pytest.raises(UnsafePickleError) as ei:
        load_pickle(bad)
    msg = str(ei.value)
    assert "\n" not in msg and str(bad) in msg and "system" in msg
    assert not marker.exists()


def test_mammal_readers_refuse_a_crafted_pickle(tmp_path):
    from moremouse.body.mammal_io import load_mouse_pkl, load_pickle_array

    marker = tmp_path / "pwned"
    bad = _crafted(tmp_path / "mouse.pkl", marker, lambda x: {"vertices": x})
    for load in (lambda: load_pickle_array(bad, (3,)), lambda: load_mouse_pkl(bad)):
        with pytest.raises(MoReMouseError, match="refusing to unpickle the global"):
            load()
    assert not marker.exists()


def test_other_globals_are_refused(tmp_path):
    import collections

    for obj in (collections.Counter(a=1), Path("/x"), RunsShell):  # harmless, but not on the allow-list
        p = tmp_path / "x.pkl"
        p.write_bytes(pickle.dumps(obj))
        with pytest.raises(UnsafePickleError):
            load_pickle(p)


@pytest.mark.parametrize("protocol", [2, 3, 4, 5])
def test_plain_data_round_trips(tmp_path, protocol):
    import scipy.sparse as sp

    data = {"a": np.arange(6.0).reshape(2, 3), "i": np.int64(3), "f": np.float32(0.5), "s": {1, 2},
            "t": (1, "x", b"\x00\xff", None, True, 1 + 2j), "l": [np.zeros(2, dtype=[("x", "f4")])],
            "fz": frozenset([3]), "sp": sp.csc_matrix(np.eye(3)), "o": np.array(["x", 1], dtype=object)}
    p = tmp_path / "d.pkl"
    p.write_bytes(pickle.dumps(data, protocol=protocol))
    got = load_pickle(p)
    assert set(got) == set(data) and got["s"] == {1, 2} and got["t"] == data["t"] and got["fz"] == frozenset([3])
    np.testing.assert_array_equal(got["a"], data["a"])
    assert got["i"] == 3 and got["f"] == np.float32(0.5) and got["l"][0].dtype == data["l"][0].dtype
    assert (got["sp"] != data["sp"]).nnz == 0 and got["o"].tolist() == ["x", 1]


@pytest.mark.parametrize("content", [b"", b"\x80\x04\x95", b"not a pickle at all"])
def test_damaged_pickle_is_one_line(tmp_path, content):
    p = tmp_path / "x.pkl"
    p.write_bytes(content)
    with pytest.raises(MoReMouseError) as ei:
        load_pickle(p)
    assert str(p) in str(ei.value) and "\n" not in str(ei.value)


@pytest.mark.assets("mammal_mouse/mouse.pkl")
def test_real_mammal_pickles_load_restricted(assets_root):
    """Every pickle of the real MAMMAL folder loads with the restricted unpickler, equal to pickle.load."""
    import scipy.sparse as sp

    files = sorted((assets_root / "mammal_mouse").rglob("*.pkl"))

    def same(a, b):
        if sp.issparse(a):
            return sp.issparse(b) and a.shape == b.shape and (a != b).nnz == 0
        if isinstance(a, np.ndarray):
            return isinstance(b, np.ndarray) and a.dtype == b.dtype and np.array_equal(a, b)
        if isinstance(a, dict):
            return a.keys() == b.keys() and all(same(a[k], b[k]) for k in a)
        if isinstance(a, (list, tuple)):
            return type(a) is type(b) and len(a) == len(b) and all(same(x, y) for x, y in zip(a, b))
        return a == b

    for f in files:
        with open(f, "rb") as fh:
            ref = pickle.load(fh)  # the test's own reference read of trusted files
        assert same(load_pickle(f), ref), f


@pytest.mark.assets("mammal_mouse/mouse.pkl")
def test_real_mammal_model_loads(assets_root):
    from moremouse.body.mammal_io import load_mammal_dir

    d = load_mammal_dir(assets_root / "mammal_mouse", with_pkl=True)
    assert d["rest_rot"].shape == (140, 3, 3) and d["pkl"]["skinning_weights"].shape == (140, 14522)


# -- torch files: weights_only everywhere --------------------------------------------------------
def test_torch_checkpoint_with_code_is_refused_and_never_runs(tmp_path):
    from moremouse.baselines.moremouse_method import load_network
    from moremouse.utils.checkpoint import CheckpointError

    marker = tmp_path / "pwned"
    p = tmp_path / "evil.ckpt"
    torch.save({"state_dict": {"net.x": torch.zeros(1)}, "hyper_parameters": RunsShell(f"touch {marker}")}, p)
    with pytest.raises(CheckpointError, match="refusing to load this checkpoint: it needs the Python object"):
        load_network(str(p))
    assert not marker.exists()


def _calls(name_test):
    for path in sorted(SRC.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Call) and name_test(node.func):
                yield path.relative_to(SRC).as_posix(), node


def _dotted(func) -> str:
    parts = []
    while isinstance(func, ast.Attribute):
        parts.append(func.attr)
        func = func.value
    if isinstance(func, ast.Name):
        parts.append(func.id)
    return ".".join(reversed(parts))


def test_torch_load_only_in_the_checkpoint_helper_and_weights_only():
    found = list(_calls(lambda f: _dotted(f) == "torch.load"))
    assert [p for p, _ in found] == ["utils/checkpoint.py"]
    for _, node in found:
        kw = {k.arg: k.value for k in node.keywords}
        assert isinstance(kw.get("weights_only"), ast.Constant) and kw["weights_only"].value is True


def test_no_plain_pickle_load_and_no_pickled_npz():
    loads = [p for p, _ in _calls(lambda f: _dotted(f) in ("pickle.load", "pickle.loads", "pickle.Unpickler"))]
    assert loads == []
    for path, node in _calls(lambda f: _dotted(f) in ("np.load", "numpy.load")):
        kw = {k.arg: k.value for k in node.keywords}
        assert not (isinstance(kw.get("allow_pickle"), ast.Constant) and kw["allow_pickle"].value), path


# -- configs cannot name code ---------------------------------------------------------------------
@pytest.mark.parametrize("cfg", [
    {"_target_": "os.system", "name": "sphere"},
    {"name": "sphere", "num_views": 4, "options": {"_target_": "os.system"}},
    {"name": "sphere", "extra": [{"x": 1}, {"_target_": "os.system"}]},
])
def test_target_refused_anywhere_in_a_component_config(cfg):
    from moremouse.registry import RegistryError, build_from_cfg

    with pytest.raises(RegistryError, match="_target_"):
        build_from_cfg("rig", cfg)


def test_target_refused_in_nested_model_components():
    from moremouse.models import MoReMouseNet
    from moremouse.registry import RegistryError

    cfg = {"encoder": {"name": "vit_tiny", "_target_": "os.system"}, "decoder": {"name": "transformer"},
           "field": {"name": "multihead_mlp"}, "renderer": {"name": "nerf"}}
    with pytest.raises(RegistryError, match="_target_"):
        MoReMouseNet.from_config(cfg)


@pytest.mark.parametrize("key", ["os.system", "os:system", "builtins.eval", "moremouse.registry.build",
                                 "subprocess.Popen"])
def test_registry_keys_cannot_name_import_paths(key):
    import sys

    from moremouse.registry import RegistryError, build_from_cfg

    before = set(sys.modules)
    with pytest.raises(RegistryError, match="unknown rig"):
        build_from_cfg("rig", {"name": key})
    assert not {m for m in set(sys.modules) - before if m.split(".")[0] in ("os", "subprocess", "builtins")}


# -- the hydra node cannot name code (issue #22 item 8) ---------------------------------------------------
def _cli(command, *args, cwd):
    import subprocess
    import sys

    env = dict(os.environ, OMP_NUM_THREADS="1", MOREMOUSE_CACHE=str(cwd / "cache"))
    env.pop("HYDRA_FULL_ERROR", None)
    return subprocess.run([sys.executable, "-c", f"from moremouse.cli.{command} import main; main()", *args],
                          capture_output=True, text=True, env=env, cwd=cwd, timeout=300)


def _error_lines(r):
    return [ln for ln in r.stderr.splitlines() if ln.startswith("error:")]


@pytest.mark.parametrize("command, extra", [("train", ["experiment=smoke", "final_eval=false"]),
                                            ("reconstruct", ["input=none.png"])])
@pytest.mark.parametrize("target, kwargs", [("builtins.open", {"file": "{victim}", "mode": "w"}),
                                            ("os.makedirs", {"name": "{victim}"})])
def test_hydra_callbacks_cannot_run_code_from_the_command_line(tmp_path, command, extra, target, kwargs):
    victim = tmp_path / "victim.txt"
    victim.write_text("precious")
    made = {k: v.format(victim=victim if target == "builtins.open" else tmp_path / "made") for k, v in kwargs.items()}
    r = _cli(command, *extra, f"+hydra.callbacks.x._target_={target}",
             *[f"+hydra.callbacks.x.{k}={v}" for k, v in made.items()], f"hydra.run.dir={tmp_path / 'run'}",
             cwd=tmp_path)
    assert r.returncode == 2, r.stderr[-2000:]
    (line,) = _error_lines(r)
    assert f"hydra.callbacks.x._target_={target}" in line and "only the project's own Hydra callbacks" in line
    assert "Traceback" not in r.stderr
    assert victim.read_text() == "precious" and not (tmp_path / "made").exists()
    assert not (tmp_path / "run").exists()  # refused before Hydra made its run folder


def test_a_shared_config_file_cannot_run_code_through_hydra(tmp_path):
    """A colleague's config file (any config group on the search path) with a logging factory or a
    callback: refused before Hydra configures logging or instantiates callbacks."""
    shared = tmp_path / "shared_configs" / "shared"
    shared.mkdir(parents=True)
    (shared / "logfactory.yaml").write_text(
        "# @package _global_\nhydra:\n  job_logging:\n    handlers:\n      x:\n"
        f"        (): os.makedirs\n        name: {tmp_path / 'made'}\n")
    (shared / "callback.yaml").write_text(
        "# @package _global_\nhydra:\n  callbacks:\n    x:\n      _target_: builtins.open\n"
        f"      file: {tmp_path / 'victim.txt'}\n      mode: w\n")
    (tmp_path / "victim.txt").write_text("precious")
    for option, expected in (("logfactory", "a logging factory ('()') names code to run"),
                             ("callback", "hydra.callbacks.x._target_=builtins.open")):
        r = _cli("evaluate", f"--config-dir={tmp_path / 'shared_configs'}", f"+shared={option}",
                 f"hydra.run.dir={tmp_path / 'run'}", cwd=tmp_path)
        assert r.returncode == 2, r.stderr[-2000:]
        (line,) = _error_lines(r)
        assert expected in line
    assert (tmp_path / "victim.txt").read_text() == "precious" and not (tmp_path / "made").exists()


def test_hydra_node_rules():
    from omegaconf import OmegaConf

    from moremouse.cli._hydra import hydra_node_problem

    default = {"launcher": {"_target_": "hydra._internal.core_plugins.basic_launcher.BasicLauncher"},
               "sweeper": {"_target_": "hydra._internal.core_plugins.basic_sweeper.BasicSweeper"},
               "job_logging": {"handlers": {"file": {"class": "logging.FileHandler", "filename": "x.log"}}},
               "callbacks": {}}
    assert hydra_node_problem(OmegaConf.create(default)) is None
    own = {**default, "callbacks": {"mine": {"_target_": "moremouse.some.Callback"}}}
    assert hydra_node_problem(own) is not None  # the project ships none: refused by default
    assert hydra_node_problem(own, allowed_callbacks=("moremouse.some.Callback",)) is None
    for bad in ({**default, "launcher": {"_target_": "os.system"}},
                {**default, "job": {"env_set": {"_target_": "os.system"}}},
                {**default, "callbacks": {"mine": {"_target_": "moremouse.some.Callback",
                                                   "arg": {"_target_": "os.system"}}}},
                {**default, "job_logging": {"handlers": {"x": {"class": "builtins.open"}}}},
                {**default, "hydra_logging": {"filters": {"x": {"()": "os.system"}}}}):
        assert hydra_node_problem(OmegaConf.create(bad), ("moremouse.some.Callback",)) is not None, bad
    # an interpolated target is judged by its value
    sneaky = OmegaConf.create({**default, "t": "builtins.open", "callbacks": {"x": {"_target_": "${t}"}}})
    assert "builtins.open" in hydra_node_problem(sneaky)
