"""Resume equivalence (#11 §6): a `moremouse-train` run stopped after 3 steps and resumed to 5
ends with exactly the state of an uninterrupted 5-step run: every tensor of the state dict, the
optimizer moments, the scheduler and every RNG stream (stage 1, experiment=smoke, real CLI).

Every run here has the schedule of one planned run (``optim.total_steps`` fixed): with the default
``total_steps: null`` the cosine schedule is as long as ``trainer.max_steps``, so a run *extended*
from 3 to 5 steps has other learning rates in its first 3 steps than a 5-step run (by design).

With batch size 2 the smoke data (2 training scenes) is one batch per epoch, so step 3 ends an
epoch; with batch size 1 step 3 is the middle of an epoch, which needs the resumable training
loader (``moremouse.data.datamodule.ResumableLoader``): a shuffling DataLoader restarts the epoch
with a new permutation and shifts every later global-RNG draw.
"""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

pytestmark = pytest.mark.slow

TOTAL = 200  # the schedule every run here shares (warm-up 1 step, cosine over 200)
COMMON = ["experiment=smoke", "stage2=none", "final_eval=false", f"optim.total_steps={TOTAL}"]


def _cmd(*overrides):
    return [sys.executable, "-m", "moremouse.cli.train", *COMMON, *overrides]


def _env(cache):
    return dict(os.environ, MOREMOUSE_CACHE=str(cache), OMP_NUM_THREADS="1")


def _train(tmp, cache, *overrides):
    r = subprocess.run(_cmd(*overrides), capture_output=True, text=True, env=_env(cache), cwd=tmp, timeout=600)
    assert r.returncode == 0, (r.stdout[-2000:], r.stderr[-3000:])
    return r


def _load(path):
    return torch.load(path, weights_only=True)


def assert_same_state(a, b):
    """Two checkpoints hold the same training state, tensor for tensor."""
    assert a["global_step"] == b["global_step"]
    sa, sb = a["state_dict"], b["state_dict"]
    assert sa.keys() == sb.keys() and len(sa) > 50
    differ = [k for k in sa if not torch.equal(sa[k], sb[k])]
    assert not differ, f"{len(differ)} of {len(sa)} tensors differ, e.g. {differ[:5]}"
    oa, ob = a["optimizer_states"][0], b["optimizer_states"][0]
    assert oa["state"].keys() == ob["state"].keys() and len(oa["state"]) > 50  # every trained parameter
    for i in oa["state"]:
        for key, val in oa["state"][i].items():
            assert torch.equal(torch.as_tensor(val), torch.as_tensor(ob["state"][i][key])), (i, key)
    assert a["lr_schedulers"] == b["lr_schedulers"]
    ra, rb = a["moremouse_rng"], b["moremouse_rng"]
    assert torch.equal(torch.as_tensor(ra["torch"]), torch.as_tensor(rb["torch"]))
    assert ra["python"] == rb["python"] and ra["numpy"] == rb["numpy"]


@pytest.mark.parametrize("num_workers", [0, 2])
def test_training_loader_resumes_mid_epoch(num_workers):
    """The training loader's state after any number of batches, loaded into a new loader, gives
    the rest of the uninterrupted sequence (across epoch ends), without touching the global RNG."""
    from moremouse.data.datamodule import EpochShuffle, ResumableLoader

    def loader():
        return ResumableLoader(list(range(7)), sampler=EpochShuffle(7, seed=42), batch_size=2, drop_last=True,
                               num_workers=num_workers, generator=torch.Generator().manual_seed(42))

    def batches(dl, n):
        out = []
        while len(out) < n:  # a new pass per epoch, as Lightning iterates
            for b in dl:
                out.append(b.tolist())
                if len(out) == n:
                    break
        return out

    rng = torch.get_rng_state()
    full = batches(loader(), 9)  # 3 batches per epoch (drop_last): 3 epochs
    assert torch.equal(torch.get_rng_state(), rng)
    epochs = [sorted(sum(full[i:i + 3], [])) for i in (0, 3, 6)]
    assert all(len(set(e)) == 6 for e in epochs) and full[0:3] != full[3:6]
    for stop in (1, 3, 4):
        first = loader()
        assert batches(first, stop) == full[:stop]
        again = loader()
        again.load_state_dict(first.state_dict())
        assert batches(again, 9 - stop) == full[stop:], stop


@pytest.fixture(scope="module")
def reference(tmp_path_factory, shared_cache):
    """Uninterrupted 5-step runs, per batch size: {batch_size: step-5 checkpoint}."""
    tmp = tmp_path_factory.mktemp("resume_ref")
    out = {}
    for bs in (1, 2):
        run = tmp / f"bs{bs}"
        _train(tmp, shared_cache, "trainer.max_steps=5", f"data.loader.batch_size={bs}", f"hydra.run.dir={run}")
        out[bs] = _load(run / "checkpoints" / "last.ckpt")
        assert out[bs]["global_step"] == 5
    # the two references really differ (so equality below is not trivially true)
    assert not torch.equal(out[1]["state_dict"]["net.encoder.cls"], out[2]["state_dict"]["net.encoder.cls"])
    return out


@pytest.mark.parametrize("bs", [2, 1], ids=["epoch_boundary", "mid_epoch"])
def test_stop_at_3_resume_to_5_equals_5(tmp_path, shared_cache, reference, bs):
    run = tmp_path / "run"
    _train(tmp_path, shared_cache, "trainer.max_steps=3", f"data.loader.batch_size={bs}", f"hydra.run.dir={run}")
    first = _load(run / "checkpoints" / "last.ckpt")
    assert first["global_step"] == 3
    assert not torch.equal(first["state_dict"]["net.encoder.cls"], reference[bs]["state_dict"]["net.encoder.cls"])
    _train(tmp_path, shared_cache, f"ckpt_path={run / 'checkpoints' / 'last.ckpt'}", "trainer.max_steps=5",
           f"data.loader.batch_size={bs}")
    assert_same_state(_load(run / "checkpoints" / "last.ckpt"), reference[bs])


def test_sigkill_after_step_3_then_resume_equals_5(tmp_path, shared_cache, reference):
    """A long run (checkpoint every step, mid-epoch at step 3) killed with SIGKILL once its step-3
    checkpoint is complete (the step-4 file exists), resumed from that checkpoint to step 5."""
    run = tmp_path / "run"
    ckpts = run / "checkpoints"
    proc = subprocess.Popen(_cmd(f"trainer.max_steps={TOTAL}", "checkpoint.every_n_steps=1",
                                 "data.loader.batch_size=1", f"hydra.run.dir={run}"),
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=_env(shared_cache), cwd=tmp_path)
    try:
        deadline = time.monotonic() + 300
        while not (ckpts / "step0000004.ckpt").exists():
            assert proc.poll() is None, f"run ended before the kill: {proc.stderr.read()[-3000:]!r}"
            assert time.monotonic() < deadline, "no step-4 checkpoint after 300 s"
            time.sleep(0.01)
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == -signal.SIGKILL
    step3 = ckpts / "step0000003.ckpt"
    assert _load(step3)["global_step"] == 3
    _train(tmp_path, shared_cache, f"ckpt_path={step3}", "trainer.max_steps=5", "data.loader.batch_size=1")
    assert_same_state(_load(ckpts / "last.ckpt"), reference[1])
    # the resumed run keeps one last.ckpt up to date (Lightning's version counter made it write
    # last-v1.ckpt beside a stale last.ckpt while the resumed run was going)
    assert not list(ckpts.glob("last-v*.ckpt")), sorted(p.name for p in ckpts.iterdir())
