"""Fitting Ψ to a mesh of the body's topology (moremouse.body.fit_mesh, moremouse-fit-mesh).

Synthetic targets are posed body meshes from known Ψ (pose-prior samples with non-zero bone
lengths); the MAMMAL and real frame-0 tests skip without the shared assets.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from moremouse.body.fit_mesh import MeshFitOptions, fit_body_to_mesh, target_for_body, trunk_joints, umeyama
from moremouse.errors import ConfigError, InputError

pytestmark = pytest.mark.usefixtures("one_thread")

FAST = dict(iterations=(10, 20, 80))


@pytest.fixture(scope="module")
def proc():
    from moremouse.registry import build

    return build("body", "procedural", resolution=2.8)  # ~1500 vertices, cached after the first build


def posed(body, seed: int = 1, frame: int = 60, bones: float = 0.3):
    """(PoseParams of one pose-prior frame with bone lengths set, its vertices (V,3) numpy mm)."""
    from moremouse.body import SyntheticPosePrior

    gt = SyntheticPosePrior(body, seed=seed).sample_sequence(frame + 20)[frame]
    gt.bone_lengths[:] = bones * torch.sin(torch.arange(body.num_bone_params, dtype=torch.float32) + 1.0)
    with torch.no_grad():
        return gt, body(gt).vertices[0].numpy()


def test_umeyama_recovers_a_similarity():
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(0)
    x = rng.normal(size=(50, 3))
    R = Rotation.from_rotvec([0.3, -1.2, 2.0]).as_matrix()
    y = 1.7 * x @ R.T + np.array([5.0, -2.0, 30.0])
    R2, t2, s2 = umeyama(x, y)
    np.testing.assert_allclose(R2, R, atol=1e-9)
    np.testing.assert_allclose(t2, [5.0, -2.0, 30.0], atol=1e-9)
    assert s2 == pytest.approx(1.7, abs=1e-9)
    R3, _, _ = umeyama(x, x @ np.diag([1, 1, -1]))  # a reflection: the best proper rotation, det +1
    assert np.linalg.det(R3) == pytest.approx(1.0)


def test_noise_free_target_is_recovered(proc):
    gt, target = posed(proc)
    params, rep = fit_body_to_mesh(proc, target, options=FAST)
    assert rep["procrustes_residual_mm"]["mean"] > 2.0  # the pose is far from a similarity of the rest mesh
    assert rep["residual_mm"]["mean"] < 0.5 and rep["residual_mm"]["max"] < 2.0, rep["residual_mm"]
    with torch.no_grad():
        v = proc(params).vertices[0].numpy()
    assert np.linalg.norm(v - target, axis=1).max() == pytest.approx(rep["residual_mm"]["max"], rel=1e-3, abs=1e-4)
    assert [s["name"] for s in rep["stages"]] == ["global", "trunk", "all"]
    assert rep["iterations"] == sum(s["iterations"] for s in rep["stages"]) > 0
    assert rep["float32_vs_float64_mm"] < 1e-3
    assert params.theta.shape == (1, proc.num_joints, 3) and params.scale.shape == (1, 1)


def test_noisy_target_recovers_the_clean_vertices(proc):
    _, clean = posed(proc, seed=2)
    noisy = clean + np.random.default_rng(0).normal(scale=1.0, size=clean.shape)
    params, rep = fit_body_to_mesh(proc, noisy, options=FAST)
    with torch.no_grad():
        v = proc(params).vertices[0].numpy()
    err_clean = np.linalg.norm(v - clean, axis=1).mean()
    assert rep["residual_mm"]["mean"] > 1.2  # |N(0, I)| has mean 1.6 mm: the fit does not chase the noise
    assert err_clean < 0.6, err_clean


def test_units_init_and_determinism(proc):
    gt, target = posed(proc, seed=3)
    a, ra = fit_body_to_mesh(proc, target / 180.0, mm_per_unit=180.0, options=dict(iterations=(3, 3, 5)))
    b, _ = fit_body_to_mesh(proc, target / 180.0, mm_per_unit=180.0, options=dict(iterations=(3, 3, 5)))
    for k, v in a.to_numpy_dict().items():
        np.testing.assert_array_equal(v, b.to_numpy_dict()[k])  # no random numbers anywhere
    assert ra["mm_per_unit"] == 180.0
    # starting from the true Ψ with no iterations gives the target back (θ ↔ canonical delta round trip)
    _, r0 = fit_body_to_mesh(proc, target, init=gt, options=dict(iterations=(0, 0, 0)))
    assert r0["residual_mm"]["max"] < 1e-2 and r0["iterations"] == 0


def test_bad_inputs_are_one_line_errors(proc):
    _, target = posed(proc)
    with pytest.raises(InputError, match="not the body's topology"):
        fit_body_to_mesh(proc, target[:-1])
    faces = proc.faces.numpy().copy()
    faces[[0, 1]] = faces[[1, 0]]
    with pytest.raises(InputError, match="different faces"):
        target_for_body(proc, target, faces)
    bad = target.copy()
    bad[3, 1] = np.nan
    with pytest.raises(InputError, match="NaN"):
        fit_body_to_mesh(proc, bad)
    with pytest.raises(ConfigError, match="unknown option"):
        MeshFitOptions.from_dict({"iters": 3})
    with pytest.raises(ConfigError, match="three integers"):
        MeshFitOptions.from_dict({"iterations": [1, 2]})
    with pytest.raises(ConfigError, match="mm_per_unit"):
        fit_body_to_mesh(proc, target, mm_per_unit=0)


def test_trunk_joints_are_a_rooted_chain(proc):
    ids = trunk_joints(proc)
    par = proc.parents.tolist()
    assert 0 in ids and all(par[j] in ids for j in ids if par[j] >= 0)
    assert set(proc.joint_groups()["spine"]) <= set(ids) and not set(proc.joint_groups()["tail"]) & set(ids)


@pytest.fixture(scope="module")
def mammal(assets_root):
    from moremouse.registry import build

    return build("body", "mammal", drop_mouth_interior=True)


@pytest.mark.assets("mammal_mouse/mouse_txt")
def test_mammal_full_topology_target(mammal):
    """A 14522-vertex target (with the mouth interior) fits the 13060-vertex body."""
    from moremouse.registry import build

    full = build("body", "mammal", drop_mouth_interior=False)
    gt, target = posed(full, seed=4, frame=100, bones=0.2)
    params, rep = fit_body_to_mesh(mammal, target, full.faces.numpy(), options=dict(iterations=(10, 20, 120)))
    assert rep["vertices"] == mammal.num_vertices == 13060
    assert rep["residual_mm"]["mean"] < 0.5, rep["residual_mm"]
    with torch.no_grad():  # the fitted Ψ drives the full body too
        v_full = full(params).vertices[0].numpy()
    assert np.linalg.norm(v_full - target, axis=1).mean() < 0.6


@pytest.mark.assets("mammal_mouse/mouse_txt", "real/markerless_mouse_1/frame0_mammal/mammal_fits_world_mm")
def test_real_frame0_fit_residual(mammal, assets_root):
    from moremouse.capture.real import load_frame0_fit

    m = load_frame0_fit(assets_root)
    params, rep = fit_body_to_mesh(mammal, m["vertices"], m["faces"], options=dict(iterations=(10, 20, 150)))
    print("frame-0 fit residual (mm):", json.dumps(rep["residual_mm"]), "in", rep["seconds"], "s")
    assert rep["residual_mm"]["mean"] < 1.0 and rep["residual_mm"]["median"] < 1.0, rep["residual_mm"]
    assert rep["procrustes_residual_mm"]["mean"] > 10 * rep["residual_mm"]["mean"]


EXE = Path(sys.executable).with_name("moremouse-fit-mesh")


def _cli(args, tmp_path):
    if not EXE.exists():
        pytest.skip(f"console script {EXE} not installed (pip install -e .)")
    env = dict(os.environ, OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")
    return subprocess.run([str(EXE), f"hydra.run.dir={tmp_path / 'run'}", *args], cwd=tmp_path, env=env,
                          capture_output=True, text=True, timeout=600)


def _write_obj(path: Path, v: np.ndarray, f: np.ndarray) -> Path:
    lines = [f"v {a:.6f} {b:.6f} {c:.6f}" for a, b, c in v] + [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in f]
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.mark.slow
def test_cli_writes_params_and_report(proc, tmp_path):
    from moremouse.body import PoseParams

    _, target = posed(proc)
    mesh = _write_obj(tmp_path / "target.obj", target, proc.faces.numpy())
    out = tmp_path / "fit" / "psi.npz"
    p = _cli([f"mesh={mesh}", f"out={out}", "body=procedural", "body.resolution=2.8",
              "fit.iterations=[10,20,80]"], tmp_path)
    assert p.returncode == 0, p.stderr[-2000:]
    summary = json.loads(p.stdout.strip().splitlines()[-1])
    report = json.loads(out.with_suffix(".json").read_text())
    assert summary["residual_mm"]["mean"] == pytest.approx(report["residual_mm"]["mean"], abs=1e-4)
    assert report["residual_mm"]["mean"] < 0.5 and report["body"]["name"] == "procedural"
    with np.load(out, allow_pickle=False) as z:
        params = PoseParams.from_numpy_dict(z)
    with torch.no_grad():
        v = proc(params).vertices[0].numpy()
    assert np.linalg.norm(v - target, axis=1).mean() == pytest.approx(report["residual_mm"]["mean"], abs=1e-3)

    small = _write_obj(tmp_path / "small.obj", target[:100], np.array([[0, 1, 2]]))
    p = _cli([f"mesh={small}", f"out={tmp_path / 'x.npz'}", "body=procedural", "body.resolution=2.8"], tmp_path)
    lines = [ln for ln in p.stderr.splitlines() if ln.startswith("error:")]
    assert p.returncode == 2 and len(lines) == 1 and "not the body's topology" in lines[0], p.stderr[-2000:]
    assert not (tmp_path / "x.npz").exists()


def test_sequence_warm_start(proc, tmp_path):
    """Two consecutive frames: the second starts from the first's Ψ (CLI list form, in process)."""
    from hydra import compose, initialize_config_module

    from moremouse.body import PoseParams
    from moremouse.cli.fit_mesh import run

    (_, a), (_, b) = posed(proc, frame=60), posed(proc, frame=61)
    paths = [str(_write_obj(tmp_path / f"f{i}.obj", v, proc.faces.numpy())) for i, v in enumerate((a, b))]
    out = tmp_path / "seq.npz"
    with initialize_config_module("moremouse.configs", version_base="1.3"):
        cfg = compose("fit_mesh", overrides=[f"mesh=[{','.join(paths)}]", f"out={out}", "body=procedural",
                                             "body.resolution=2.8", "fit.iterations=[10,20,80]",
                                             "warm_fit={iterations:[0,0,40]}"])
    report = run(cfg)
    frames = report["frames"]
    assert [f["warm_start"] for f in frames] == [False, True] and frames[1]["stages"][0]["iterations"] == 0
    assert all(f["residual_mm"]["mean"] < 0.5 for f in frames), [f["residual_mm"] for f in frames]
    with np.load(out, allow_pickle=False) as z:
        params = PoseParams.from_numpy_dict(z)
    assert params.batch_size == 2
    with torch.no_grad():
        v = proc(params).vertices.numpy()
    assert np.linalg.norm(v[1] - b, axis=1).mean() == pytest.approx(frames[1]["residual_mm"]["mean"], abs=1e-3)
