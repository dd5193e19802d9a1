"""The one asset-skip mechanism of tests/conftest.py: the ``assets`` marker (with the paths a test
reads) and the ``assets_root`` fixture, run in a separate pytest on a fake asset folder."""

import os
import shutil
import subprocess
import sys
from pathlib import Path

TESTS = Path(__file__).resolve().parent

SAMPLE = '''
import pytest

@pytest.mark.assets("present.txt")
def test_present(assets_root):
    assert (assets_root / "present.txt").is_file()

@pytest.mark.assets("present.txt", "absent.txt")
def test_missing_path():
    raise AssertionError("must be skipped before it runs")

def test_fixture_only(assets_root):
    assert assets_root.is_dir()

def test_plain():
    pass
'''


def _run(tmp_path, assets, *args):
    (tmp_path / "suite").mkdir(exist_ok=True)
    shutil.copy(TESTS / "conftest.py", tmp_path / "suite" / "conftest.py")
    (tmp_path / "suite" / "test_sample.py").write_text(SAMPLE)
    (tmp_path / "suite" / "pytest.ini").write_text("[pytest]\nmarkers =\n    assets: needs ../shared/assets\n")
    env = dict(os.environ, MOREMOUSE_ASSETS=str(assets), OMP_NUM_THREADS="1")
    r = subprocess.run([sys.executable, "-m", "pytest", "-q", "-rs", "-p", "no:cacheprovider", *args],
                       cwd=tmp_path / "suite", env=env, capture_output=True, text=True, timeout=300)
    return r.stdout + r.stderr


def test_marker_skips_with_one_reason_and_the_env_override(tmp_path):
    assets = tmp_path / "assets"
    assets.mkdir()
    (assets / "present.txt").write_text("x")
    out = _run(tmp_path, assets)
    assert "3 passed, 1 skipped" in out, out
    assert "needs real assets: absent.txt not found (set MOREMOUSE_ASSETS" in out, out
    out = _run(tmp_path, tmp_path / "no_such_folder")
    assert "1 passed, 3 skipped" in out, out
    assert "SKIPPED [3] conftest.py" in out and "needs real assets: the real-asset folder not found" in out, out


def test_the_fixture_applies_the_marker(tmp_path):
    assets = tmp_path / "assets"
    assets.mkdir()
    out = _run(tmp_path, assets, "-m", "not assets")
    assert "1 passed, 3 deselected" in out, out
