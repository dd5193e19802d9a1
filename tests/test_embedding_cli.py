"""``moremouse-embed`` end to end in a subprocess (procedural body, tiny resolution)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

EXE = Path(sys.executable).with_name("moremouse-embed")


def _run(args, tmp_path):
    if not EXE.exists():
        pytest.skip(f"console script {EXE} not installed (pip install -e .)")
    env = dict(os.environ, MOREMOUSE_CACHE=str(tmp_path / "cache"))
    return subprocess.run([str(EXE), f"hydra.run.dir={tmp_path / 'run'}", *args], cwd=tmp_path, env=env,
                          capture_output=True, text=True, timeout=600)


@pytest.mark.slow
def test_embed_cli_procedural_body(tmp_path):
    out, png = tmp_path / "emb.npz", tmp_path / "emb.png"
    p = _run([f"out={out}", "body=procedural", "body.target_vertices=400", "loss.iterations=3",
              f"preview={png}", "preview_size=96"], tmp_path)
    assert p.returncode == 0, p.stderr[-2000:]
    summary = json.loads(p.stdout.strip().splitlines()[-1])
    with np.load(out) as z:
        n = len(z["vertices"])
        assert z["embedding"].shape == (n, 3) and z["colors"].shape == (n, 3) and z["faces"].shape[1] == 3
        assert z["colors"].min() >= 0 and z["colors"].max() <= 1
        assert float(z["stress"]) == pytest.approx(summary["normalized_stress"])
        assert 0 < float(z["stress"]) < 0.2 and float(z["correlation"]) > 0.95
    assert summary["vertices"] == n and png.stat().st_size > 0
    assert list((tmp_path / "cache" / "embeddings").glob("*.npz"))  # cached for the next run


@pytest.mark.slow
def test_embed_cli_needs_out(tmp_path):
    p = _run(["body=procedural"], tmp_path)
    assert p.returncode == 2 and "out=FILE.npz is required" in p.stderr


def test_mesh_file_input_matches_body_key(tmp_path):
    """``mesh=FILE`` reads any trimesh format, keeps vertex order, keys the cache like a body."""
    import torch
    import trimesh
    from omegaconf import OmegaConf

    from moremouse.cli.embed import _mesh_from_cfg

    m = trimesh.creation.icosphere(subdivisions=1)
    path = tmp_path / "s.ply"
    m.export(path)
    v, f, key = _mesh_from_cfg(OmegaConf.create({"mesh": str(path), "mesh_scale": 2.0, "body": None}))
    np.testing.assert_allclose(v, 2.0 * m.vertices, atol=1e-6)
    np.testing.assert_array_equal(f, m.faces)

    from conftest import static_body

    assert key == static_body(torch.from_numpy(v), torch.from_numpy(f)).mesh_key()
    with pytest.raises(FileNotFoundError, match="not found"):
        _mesh_from_cfg(OmegaConf.create({"mesh": str(tmp_path / "missing.obj"), "mesh_scale": 1.0}))
