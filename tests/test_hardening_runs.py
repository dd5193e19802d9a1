"""Issue #11 §1, never lose or mix a run: the run-folder lock, distinct default run folders, resume
checks that write nothing when they refuse (and keep the original config), eval refusing a
non-empty ``out``, render refusing a data root made with other settings, files created with the
umask's mode."""

import hashlib
import json
import os
import signal
import stat
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from moremouse.errors import MoReMouseError, RunDirError

SMOKE = ["experiment=smoke", "stage2=none", "final_eval=false", "trainer.max_steps=2"]
RENDER = ["data.generation.num_frames=12", "data.generation.resolution=32", "data.generation.scenes_per_shard=2",
          "data.generation.train.max_frames=2", "data.generation.train.views_per_scene=4",
          "data.generation.eval.max_frames=2", "preview_scenes=0", "progress=false"]


def cli(command, *args, cwd, cache, timeout=600, umask=None):
    env = dict(os.environ, MOREMOUSE_CACHE=str(cache), OMP_NUM_THREADS="1")
    env.pop("HYDRA_FULL_ERROR", None)
    cmd = [sys.executable, "-c", f"from moremouse.cli.{command} import main; main()", *args]
    pre = None if umask is None else (lambda: os.umask(umask))
    return subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=cwd, timeout=timeout, preexec_fn=pre)


def error_lines(r):
    return [ln for ln in r.stderr.splitlines() if ln.startswith("error:")]


def digest(folder: Path) -> dict:
    """{relative path: sha1} of every file below ``folder`` but the lock (it names its holder) and
    Hydra's job logs (appended to by every command run there)."""
    return {str(p.relative_to(folder)): hashlib.sha1(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file() and p.name != ".lock" and p.suffix != ".log"}


@pytest.fixture(scope="module")
def trained(tmp_path_factory, shared_cache):
    tmp = tmp_path_factory.mktemp("runs")
    run = tmp / "run"
    r = cli("train", *SMOKE, f"hydra.run.dir={run}", cwd=tmp, cache=shared_cache)
    assert r.returncode == 0, r.stderr[-3000:]
    return tmp, run


# -- the run-folder lock -----------------------------------------------------------------------

def test_run_lock_is_exclusive_and_released(tmp_path):
    from moremouse.cli.run_guard import RunLock

    first = RunLock(tmp_path).acquire()
    with pytest.raises(RunDirError, match="in use by another moremouse-train"):
        RunLock(tmp_path).acquire()
    first.release()
    RunLock(tmp_path).acquire().release()


def test_run_lock_of_a_killed_process_is_free(tmp_path):
    code = ("import sys, time; from moremouse.cli.run_guard import RunLock; "
            f"lock = RunLock({str(tmp_path)!r}).acquire(); print('locked', flush=True); time.sleep(60)")
    p = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    try:
        assert p.stdout.readline().strip() == "locked"
        from moremouse.cli.run_guard import RunLock

        with pytest.raises(RunDirError, match=f"pid {p.pid}"):
            RunLock(tmp_path).acquire()
    finally:
        p.send_signal(signal.SIGKILL)
        p.wait()
    RunLock(tmp_path).acquire().release()  # the OS dropped the dead holder's lock: no stale lock


@pytest.mark.slow
def test_second_train_into_a_held_folder_is_refused(tmp_path):
    from moremouse.cli.run_guard import RunLock

    run = tmp_path / "run"
    run.mkdir()
    holder = RunLock(run).acquire()  # as a running moremouse-train holds it
    try:
        r = cli("train", *SMOKE, f"hydra.run.dir={run}", cwd=tmp_path, cache=tmp_path / "cache")
    finally:
        holder.release()
    assert r.returncode == 2, r.stderr[-2000:]
    assert len(error_lines(r)) == 1 and "in use by another moremouse-train" in error_lines(r)[0]
    assert "Traceback" not in r.stderr
    assert sorted(p.name for p in run.iterdir()) == [".lock"]  # no config, no .hydra/, no job log
    assert not (tmp_path / "cache" / "data").exists()  # refused before the dataset was set up


@pytest.mark.slow
def test_default_run_folders_of_concurrent_runs_differ(tmp_path):
    env = dict(os.environ, MOREMOUSE_CACHE=str(tmp_path / "cache"), OMP_NUM_THREADS="1")
    cmd = [sys.executable, "-c", "from moremouse.cli.train import main; main()", "experiment=smoke",
           "trainer.max_steps=abc"]  # refused at once, after Hydra made its run folder
    procs = [subprocess.Popen(cmd, cwd=tmp_path, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
             for _ in range(2)]
    assert [p.wait(timeout=300) for p in procs] == [2, 2]
    folders = sorted((tmp_path / "outputs" / "train").iterdir())
    assert len(folders) == 2
    assert {f.name.rsplit("_pid", 1)[1] for f in folders} == {str(p.pid) for p in procs}


# -- resume ------------------------------------------------------------------------------------

@pytest.mark.slow
def test_new_run_into_a_trained_folder_leaves_it_untouched(trained, shared_cache):
    tmp, run = trained
    before, log_before = digest(run), (run / "_hydra.log").read_bytes()
    r = cli("train", *SMOKE, f"hydra.run.dir={run}", cwd=tmp, cache=shared_cache)
    assert r.returncode == 2 and "already holds the checkpoints" in error_lines(r)[0]
    assert digest(run) == before  # .hydra/ and config.yaml included
    assert (run / "_hydra.log").read_bytes() == log_before  # the job log is not appended to either


@pytest.mark.slow
def test_resume_with_other_settings_is_refused_before_any_write(trained, shared_cache):
    tmp, run = trained
    before = digest(run)
    r = cli("train", *SMOKE, f"ckpt_path={run / 'checkpoints' / 'last.ckpt'}", "optim.lr=0.01",
            "model.patch_size=10", "trainer.max_steps=3", f"hydra.run.dir={tmp / 'h1'}", cwd=tmp, cache=shared_cache)
    assert r.returncode == 2, r.stderr[-2000:]
    (line,) = error_lines(r)
    assert "trained with other settings" in line and "optim.lr (checkpoint 0.004, config 0.01)" in line
    assert "model.patch_size (checkpoint 12, config 10)" in line
    assert digest(run) == before


@pytest.mark.slow
def test_resume_keeps_the_original_config(trained, shared_cache):
    tmp, run = trained
    original = (run / "config.yaml").read_bytes()
    hydra_before = digest(run / ".hydra")
    r = cli("train", *SMOKE, f"ckpt_path={run / 'checkpoints' / 'last.ckpt'}", "trainer.max_steps=3",
            f"hydra.run.dir={tmp / 'h2'}", cwd=tmp, cache=shared_cache)
    assert r.returncode == 0, r.stderr[-3000:]
    assert (run / "config.yaml").read_bytes() == original
    assert "max_steps: 3" in (run / "config-resume-1.yaml").read_text()
    assert {k: v for k, v in digest(run / ".hydra").items() if not k.startswith("resume-")} == hydra_before
    assert (run / ".hydra" / "resume-1" / "overrides.yaml").is_file()
    assert torch.load(run / "checkpoints" / "last.ckpt", weights_only=True)["global_step"] == 3


def test_hparam_differences_name_every_key():
    from omegaconf import OmegaConf

    from moremouse.cli.run_guard import hparam_differences

    cfg = OmegaConf.create({"model": {"a": 1, "b": {"c": [1, 2]}}, "optim": {"lr": 0.1}, "fg_ray_fraction": 0.5})
    saved = {"model": {"a": 1.0, "b": {"c": (1, 2)}}, "optim": {"lr": 0.2, "old": 1}, "fg_ray_fraction": 0.5,
             "visuals": {"out_dir": "/elsewhere"}}
    assert hparam_differences(saved, cfg) == ["optim.lr (checkpoint 0.2, config 0.1)",
                                              "optim.old (checkpoint 1, config '<absent>')"]


# -- moremouse-eval out=DIR --------------------------------------------------------------------

@pytest.mark.slow
def test_eval_refuses_a_nonempty_out(trained, shared_cache):
    tmp, run = trained
    before = digest(run)
    r = cli("evaluate", f"out={run}", f"hydra.run.dir={tmp / 'h3'}", cwd=tmp, cache=shared_cache)
    assert r.returncode == 2, r.stderr[-2000:]
    (line,) = error_lines(r)
    assert f"evaluation output folder {run} is not empty" in line and "overwrite=true" in line
    assert digest(run) == before


def test_refuse_nonempty_rules(tmp_path):
    from moremouse.utils.output_folders import refuse_nonempty

    assert refuse_nonempty(tmp_path / "absent", False, "x") == tmp_path / "absent"
    (tmp_path / ".hydra").mkdir()
    (tmp_path / "_hydra.log").write_text("")
    refuse_nonempty(tmp_path, False, "x")  # Hydra's own files do not count
    (tmp_path / "results.csv").write_text("")
    with pytest.raises(RunDirError, match="results.csv"):
        refuse_nonempty(tmp_path, False, "x")
    refuse_nonempty(tmp_path, True, "x")


# -- moremouse-render into an existing data.root -----------------------------------------------

@pytest.mark.slow
def test_render_refuses_a_root_made_with_other_settings(tmp_path):
    root = tmp_path / "data"
    r = cli("render", *RENDER, f"data.root={root}", f"hydra.run.dir={tmp_path / 'r1'}", cwd=tmp_path,
            cache=tmp_path / "cache", umask=0o002)
    assert r.returncode == 0, r.stderr[-3000:]
    modes = {stat.S_IMODE(p.stat().st_mode) for p in root.rglob("*") if p.is_file()}
    assert modes == {0o664}  # shards, indices, manifest, settings: shareable by a group (umask 002)
    before = digest(root)
    assert json.loads((root / "settings.json").read_text())["generation"]["resolution"] == 32
    r = cli("render", *RENDER, "data.generation.resolution=24", f"data.root={root}",
            f"hydra.run.dir={tmp_path / 'r2'}", cwd=tmp_path, cache=tmp_path / "cache")
    assert r.returncode == 2, r.stderr[-2000:]
    (line,) = error_lines(r)
    assert "made with other settings (generation differ)" in line
    assert digest(root) == before  # manifest and shards untouched
    # a root made before settings records existed is compared with its manifest
    (root / "settings.json").unlink()
    r = cli("render", *RENDER, "data.generation.resolution=24", f"data.root={root}",
            f"hydra.run.dir={tmp_path / 'r3'}", cwd=tmp_path, cache=tmp_path / "cache")
    assert r.returncode == 2 and "other settings (generation differ)" in error_lines(r)[0]
    # the same settings resume (nothing left to write)
    r = cli("render", *RENDER, f"data.root={root}", f"hydra.run.dir={tmp_path / 'r4'}", cwd=tmp_path,
            cache=tmp_path / "cache")
    assert r.returncode == 0, r.stderr[-3000:]
    stats = json.loads((tmp_path / "r4" / "render_stats.json").read_text())
    assert stats["written_shards"] == 0 and stats["complete"]


def test_render_and_capture_share_the_settings_check(tmp_path):
    from moremouse.utils.output_folders import claim_settings, refuse_other_settings

    rec = tmp_path / "settings.json"
    claim_settings(rec, {"a": 1, "b": [1, 2]}, "thing")
    claim_settings(rec, {"b": (1, 2), "a": 1}, "thing")  # same settings: passes (a resume)
    with pytest.raises(RunDirError, match=r"holds a thing made with other settings \(a differ\)"):
        claim_settings(rec, {"a": 2, "b": [1, 2]}, "thing")
    import moremouse.capture.writer as writer

    assert writer.refuse_other_settings is refuse_other_settings  # capture refuses through the same helper


def test_a_fixed_data_root_with_other_settings_is_refused(tmp_path):
    from moremouse.data.generate import ensure_dataset
    from moremouse.data.shards import FORMAT, write_manifest

    gen = {"num_frames": 12, "resolution": 32}
    write_manifest(tmp_path, {"format": FORMAT, "generation": gen, "body": {"name": "procedural"},
                              "pose_prior": {"name": "synthetic"}, "splits": {}})
    body, prior = {"name": "procedural"}, {"name": "synthetic"}
    assert ensure_dataset({"root": str(tmp_path), "generation": gen}, body, prior) == (tmp_path, None)
    with pytest.raises(RunDirError, match=r"other settings \(generation differ\)"):
        ensure_dataset({"root": str(tmp_path), "generation": {**gen, "resolution": 64}}, body, prior)


def test_render_refuses_a_folder_that_is_not_a_dataset(tmp_path):
    root = tmp_path / "home"
    root.mkdir()
    (root / "thesis.tex").write_text("x")
    r = cli("render", *RENDER, f"data.root={root}", f"hydra.run.dir={tmp_path / 'r'}", cwd=tmp_path,
            cache=tmp_path / "cache")
    assert r.returncode == 2 and "not a dense-view dataset" in error_lines(r)[0]
    assert sorted(p.name for p in root.iterdir()) == ["thesis.tex"]


# -- file modes --------------------------------------------------------------------------------

@pytest.mark.parametrize("umask", [0o022, 0o002, 0o077])
def test_atomic_files_get_the_umask_mode(tmp_path, umask):
    from moremouse.utils.paths import atomic_path

    old = os.umask(umask)
    try:
        with atomic_path(tmp_path / "f.json") as tmp:
            tmp.write_text("{}")
    finally:
        os.umask(old)
    assert stat.S_IMODE((tmp_path / "f.json").stat().st_mode) == 0o666 & ~umask


def test_user_errors_are_one_type():
    from moremouse.errors import ConfigError, InputNotFoundError
    from moremouse.registry import RegistryError

    for cls in (ConfigError, InputNotFoundError, RunDirError, RegistryError):
        assert issubclass(cls, MoReMouseError)
    assert issubclass(RunDirError, FileExistsError) and issubclass(InputNotFoundError, FileNotFoundError)


# -- issue #22: every output folder is locked and checked before any work -----------------------------

def test_eval_into_a_held_out_is_refused(tmp_path):
    from moremouse.utils.output_folders import FolderLock

    out = tmp_path / "ev"
    out.mkdir()
    holder = FolderLock(out, "moremouse-eval").acquire()  # as a running moremouse-eval holds it
    try:
        r = cli("evaluate", f"out={out}", f"hydra.run.dir={tmp_path / 'h'}", cwd=tmp_path, cache=tmp_path / "cache")
    finally:
        holder.release()
    assert r.returncode == 2, r.stderr[-2000:]
    (line,) = error_lines(r)
    assert f"evaluation output folder (out=) {out} is in use by another moremouse-eval (pid {os.getpid()} " in line
    assert sorted(p.name for p in out.iterdir()) == [".lock"]  # nothing written
    assert not (tmp_path / "cache" / "data").exists()  # before the dataset


def test_eval_checks_emptiness_again_under_the_lock(tmp_path, monkeypatch):
    """The first check runs before the lock (a refused folder is not touched, its lock file included);
    a run that finished between that check and the lock is caught by the second one."""
    from omegaconf import OmegaConf

    import moremouse.cli.evaluate as ev
    from moremouse.utils import output_folders

    out = tmp_path / "ev"
    real_lock = output_folders.lock_output_folder

    def lock_after_another_run(folder, *args):
        Path(folder).mkdir(parents=True, exist_ok=True)
        (Path(folder) / "results.csv").write_text("the other run's results")  # it finished meanwhile
        return real_lock(folder, *args)

    monkeypatch.setattr(ev, "lock_output_folder", lock_after_another_run)
    monkeypatch.setattr(ev, "_evaluate", lambda cfg, out: pytest.fail("evaluated into a folder with results"))
    monkeypatch.setattr(ev, "check_config", lambda cfg, groups: None)
    with pytest.raises(RunDirError, match="is not empty"):
        ev.run(OmegaConf.create({"out": str(out), "overwrite": False}))
    assert (out / "results.csv").read_text() == "the other run's results"


def _unwritable(tmp_path):
    if os.geteuid() == 0:  # root ignores permission bits
        if not os.path.isdir("/sys"):
            pytest.skip("running as root without /sys: no unwritable folder to test with")
        return Path("/sys/moremouse-test")
    d = tmp_path / "ro"
    d.mkdir()
    d.chmod(0o555)
    return d / "out"


@pytest.mark.parametrize("case", ["file", "below_a_file", "unwritable"])
@pytest.mark.parametrize("command", ["evaluate", "reconstruct", "train", "fit_mesh"])
def test_outputs_that_cannot_be_written_are_one_line_before_any_work(tmp_path, command, case):
    blocker = tmp_path / "blocker"
    blocker.write_text("mine")
    folder = {"file": blocker, "below_a_file": blocker / "sub", "unwritable": _unwritable(tmp_path)}[case]
    hydra_dir = tmp_path / "h"
    if command == "evaluate":
        args = [f"out={folder}", f"hydra.run.dir={hydra_dir}"]
    elif command == "reconstruct":
        args = ["ckpt_path=none.ckpt", f"input={blocker}", f"out={folder}", f"hydra.run.dir={hydra_dir}"]
    elif command == "train":
        args = [*SMOKE, f"hydra.run.dir={folder}"]
    else:
        args = [f"mesh={blocker}", f"out={folder / 'psi.npz' if case != 'file' else folder}",
                f"hydra.run.dir={hydra_dir}"]
        if case == "file":
            args[1] = f"out={tmp_path / 'adir'}.npz"
            (tmp_path / "adir.npz").mkdir()
    r = cli(command, *args, cwd=tmp_path, cache=tmp_path / "cache")
    assert r.returncode == 2, r.stderr[-2000:]
    assert "Traceback" not in r.stderr, r.stderr[-2000:]
    (line,) = error_lines(r)
    assert "is not writable" in line or "is a folder; give a file name" in line, line
    assert blocker.read_text() == "mine"
    assert not (tmp_path / "cache" / "data").exists()


def _fit_mesh_cfg(tmp_path, *overrides):
    from hydra import compose, initialize_config_module

    from moremouse.registry import build

    body = build("body", "procedural", resolution=2.8)
    v, f = body.rest_vertices.numpy(), body.faces.numpy()
    mesh = tmp_path / "target.obj"
    mesh.write_text("\n".join([f"v {a:.5f} {b:.5f} {c:.5f}" for a, b, c in v] +
                              [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in f]) + "\n")
    with initialize_config_module("moremouse.configs", version_base="1.3"):
        return compose("fit_mesh", overrides=[f"mesh={mesh}", f"out={tmp_path / 'psi.npz'}", "body=procedural",
                                              "body.resolution=2.8", "fit.iterations=[2,2,4]", *overrides])


def test_fit_mesh_never_overwrites_and_refuses_before_the_fit(tmp_path, monkeypatch):
    import moremouse.body.fit_mesh as fm
    from moremouse.cli.fit_mesh import run

    (tmp_path / "psi.npz").write_bytes(b"an earlier result")
    monkeypatch.setattr(fm, "fit_body_to_meshes", lambda *a, **k: pytest.fail("the fit ran"))
    with pytest.raises(RunDirError, match=r"out .*psi.npz already exists; .*overwrite=true"):
        run(_fit_mesh_cfg(tmp_path))
    (tmp_path / "psi.npz").unlink()
    (tmp_path / "psi.json").write_text("an earlier report")
    with pytest.raises(RunDirError, match=r"report .*psi.json already exists"):
        run(_fit_mesh_cfg(tmp_path))
    monkeypatch.undo()
    report = run(_fit_mesh_cfg(tmp_path, "overwrite=true"))  # asked for: replaced
    assert report["residual_mm"]["mean"] < 5 and json.loads((tmp_path / "psi.json").read_text())["out"]


def test_fit_mesh_does_not_replace_a_result_that_appeared_during_the_fit(tmp_path, monkeypatch):
    import moremouse.body.fit_mesh as fm
    from moremouse.cli.fit_mesh import run

    real = fm.fit_body_to_meshes

    def fit_while_another_run_writes(*a, **k):
        out = real(*a, **k)
        (tmp_path / "psi.npz").write_bytes(b"the other run's result")
        return out

    monkeypatch.setattr(fm, "fit_body_to_meshes", fit_while_another_run_writes)
    with pytest.raises(RunDirError, match="appeared while fitting"):
        run(_fit_mesh_cfg(tmp_path))
    assert (tmp_path / "psi.npz").read_bytes() == b"the other run's result"
    assert not list(tmp_path.glob(".psi.*"))  # no temp file left
