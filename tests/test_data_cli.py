"""moremouse-render end to end in a subprocess on a tiny config (real components), then resumed."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

pytestmark = pytest.mark.slow

OVERRIDES = ["data.generation.num_frames=12", "data.generation.resolution=32", "data.generation.scenes_per_shard=2",
             "data.generation.train.max_frames=2", "data.generation.train.views_per_scene=4",
             "data.generation.eval.max_frames=2", "preview_scenes=2", "progress=false"]


def _run(tmp_path: Path, *extra: str) -> subprocess.CompletedProcess:
    env = dict(os.environ, HYDRA_FULL_ERROR="1")  # the user cache keeps the embedding between runs
    cmd = [sys.executable, "-c", "from moremouse.cli.render import main; main()", *OVERRIDES,
           f"paths.data_dir={tmp_path / 'data'}", f"hydra.run.dir={tmp_path / 'run'}", *extra]
    return subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=tmp_path, timeout=240)


def test_render_cli_generates_resumes_and_previews(tmp_path):
    p = _run(tmp_path)
    assert p.returncode == 0, p.stderr[-3000:]
    assert "dense-view dataset complete" in p.stdout
    stats = json.loads((tmp_path / "run" / "render_stats.json").read_text())
    root = Path(stats["root"])
    assert root.parent == tmp_path / "data" and stats["scenes"] == {"train": 4, "eval": 2}
    assert stats["written_shards"] == 3 and (root / "manifest.json").is_file()
    grid = np.asarray(Image.open(stats["preview"]))
    assert grid.shape == (2 * 2 * 32, 4 * 32, 3) and grid.std() > 5
    p2 = _run(tmp_path)
    assert p2.returncode == 0, p2.stderr[-3000:]
    again = json.loads((tmp_path / "run" / "render_stats.json").read_text())
    assert again["written_shards"] == 0 and again["skipped_shards"] == 3


def test_render_cli_bad_config_is_one_error(tmp_path):
    env = dict(os.environ)
    env.pop("HYDRA_FULL_ERROR", None)
    cmd = [sys.executable, "-c", "from moremouse.cli.render import main; main()", *OVERRIDES,
           "data.engine.name=bogus", f"paths.data_dir={tmp_path / 'data'}",
           f"hydra.run.dir={tmp_path / 'run'}"]
    p = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=tmp_path, timeout=240)
    assert p.returncode == 2 and "data.engine.name" in p.stderr and "Traceback" not in p.stderr
