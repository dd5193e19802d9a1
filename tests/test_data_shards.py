"""Shard writer / reader round trip, resume, shard ranges, crash safety."""

import json
import tarfile

import numpy as np
import pytest

from moremouse.data.codec import FIELDS, decode, encode
from moremouse.data.generate import DenseViewGenerator
from moremouse.data.shards import ShardReader, read_manifest, write_shard
from test_data_fakes import BallSource, tiny_generation

BODY, PRIOR = {"name": "procedural"}, {"name": "synthetic", "seed": 0}


def _scenes(rng, n=3, views=4, size=16):
    return [{"key": f"s{i:05d}", "meta": {"frame": i, "set": 0, "split": "train"}, "views": {
        "rgb": rng.random((views, size, size, 3)), "mask": (rng.random((views, size, size, 1)) > 0.5) * 1.0,
        "depth": rng.random((views, size, size, 1)) * 3, "normal": rng.random((views, size, size, 3)) * 2 - 1,
        "embedding": rng.random((views, size, size, 3))}} for i in range(n)]


def test_codec_round_trip_precision():
    rng = np.random.default_rng(0)
    for field, (ext, c) in FIELDS.items():
        x = rng.random((8, 9, c)).astype(np.float32) * (2 if field == "normal" else 1) - (1 if field == "normal" else 0)
        y = decode(field, encode(field, x))
        assert y.shape == (8, 9, c) and y.dtype == np.float32
        tol = 2e-3 if ext == "npy" else (1 / 255 if field == "normal" else 0.5 / 255) + 1e-6
        assert np.abs(y - x).max() <= tol, field
    with pytest.raises(ValueError, match="must be"):
        encode("rgb", np.zeros((4, 4, 1)))


def test_shard_round_trip_and_webdataset_layout(tmp_path):
    rng = np.random.default_rng(1)
    scenes = _scenes(rng)
    doc = write_shard(tmp_path, 0, scenes)
    assert [s["key"] for s in doc["scenes"]] == ["s00000", "s00001", "s00002"]
    with tarfile.open(tmp_path / "shard-000000.tar") as tar:
        names = tar.getnames()
    assert "s00001.json" in names and "s00001.003.rgb.png" in names and "s00002.000.depth.npy" in names
    r = ShardReader(tmp_path)
    assert len(r) == 3 and r.meta(2)["frame"] == 2
    got = r.views(1, [3, 0], ["rgb", "mask", "depth", "normal", "embedding"])
    src = scenes[1]["views"]
    assert np.abs(got["rgb"] - src["rgb"][[3, 0]]).max() <= 0.5 / 255 + 1e-6
    assert np.array_equal(got["mask"], src["mask"][[3, 0]].astype(np.float32))
    assert np.abs(got["depth"] - src["depth"][[3, 0]]).max() < 2e-3
    assert np.abs(got["normal"] - src["normal"][[3, 0]]).max() <= 1 / 255 + 1e-6
    assert not list(tmp_path.glob(".*"))  # no temp leftovers
    # a truncated tar is not a complete shard
    tar_path = tmp_path / "shard-000000.tar"
    tar_path.write_bytes(tar_path.read_bytes()[:1000])
    with pytest.raises(FileNotFoundError, match="incomplete"):
        ShardReader(tmp_path)


def _gen(root, **kw):
    return DenseViewGenerator(tiny_generation(**kw), BODY, PRIOR, root, source=BallSource())


def test_generation_resume_and_ranges(tmp_path):
    root = tmp_path / "ds"
    g = _gen(root)
    n_shards = len(g.table)
    assert [len(g.plan[s]) for s in ("train", "eval")] == [6, 2] and n_shards == 4
    part = g.run(shard_range=[0, 2], progress=False)
    assert part["written_shards"] == 2 and not part["complete"] and not (root / "manifest.json").exists()
    full = _gen(root).run(progress=False)
    assert full["written_shards"] == 2 and full["skipped_shards"] == 2 and full["complete"]
    man = read_manifest(root)
    assert man["splits"]["train"]["num_scenes"] == 6 and man["splits"]["eval"]["num_views"] == 4
    files = sorted(p for p in root.rglob("*") if p.is_file())
    stamp = {p: p.stat().st_mtime_ns for p in files}
    # break train shard 1 (truncated tar) and leave a stale temp file as a killed writer would
    bad = root / "train" / "shard-000001.tar"
    bad.write_bytes(bad.read_bytes()[:512])
    (root / "train" / ".shard-000001.tar.abc123.tar").write_bytes(b"partial")
    (root / "manifest.json").unlink()
    src = BallSource()
    res = DenseViewGenerator(tiny_generation(), BODY, PRIOR, root, source=src).run(progress=False)
    assert res["written_shards"] == 1 and res["complete"] and src.calls == 2  # only the broken shard's 2 scenes
    for p, t in stamp.items():
        if p.name not in ("shard-000001.tar", "shard-000001.json", "manifest.json") or p.parent.name == "eval":
            assert p.stat().st_mtime_ns == t, p
    assert not [p for p in root.rglob(".*")]
    assert len(ShardReader(root / "train")) == 6
    # nothing left to do
    again = _gen(root).run(progress=False)
    assert again["written_shards"] == 0 and again["skipped_shards"] == n_shards


def test_crash_leaves_no_half_written_shard(tmp_path):
    root = tmp_path / "ds"
    g = DenseViewGenerator(tiny_generation(), BODY, PRIOR, root, source=BallSource())
    frames = [s.frame for s in g.plan["train"]]
    g.source.fail_on = frames[3]  # the second scene of train shard 1
    with pytest.raises(RuntimeError, match="simulated crash"):
        g.run(progress=False)
    crashed = frames.index(frames[3]) // 2
    assert crashed == 1
    assert not (root / "train" / f"shard-{crashed:06d}.tar").exists()
    assert not (root / "train" / f"shard-{crashed:06d}.json").exists()
    assert not [p for p in root.rglob(".*")]
    for j in range(crashed):
        assert json.loads((root / "train" / f"shard-{j:06d}.json").read_text())["scenes"]


def test_bad_shard_range(tmp_path):
    with pytest.raises(ValueError, match="shard_range"):
        _gen(tmp_path).run(shard_range=[3, 1], progress=False)


def test_lightning_predict_engine_writes_pending_shards(tmp_path):
    from moremouse.data.distributed import run_lightning

    root = tmp_path / "ds"
    _gen(root).run(shard_range=[1, 2], progress=False)
    before = (root / "train" / "shard-000001.tar").stat().st_mtime_ns
    res = run_lightning(_gen(root), devices=1, accelerator="cpu", progress=False)
    assert res["written_shards"] == 3 and res["complete"]
    assert (root / "train" / "shard-000001.tar").stat().st_mtime_ns == before
    assert read_manifest(root)["splits"]["eval"]["num_scenes"] == 2
    assert len(ShardReader(root / "eval")) == 2 and not [p for p in root.rglob(".*")]
