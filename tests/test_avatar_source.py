"""The AGAM avatar as a dense-view scene source (``scene_source`` key ``agam``): shapes and ranges,
determinism, centring like the mesh source, resume of a render, the checkpoint's sha256 in the
dataset key, refused body mismatch / missing checkpoint, ``data=paper`` composition, and (slow) the
CLI chain: train a 2-step avatar, render a tiny avatar dataset, train MoReMouse 2 steps on it."""

import json
import os
import subprocess
import sys

import pytest
import torch

from moremouse.errors import ConfigError, InputNotFoundError

pytestmark = pytest.mark.usefixtures("one_thread")

BODY = {"name": "procedural", "target_vertices": 500}
AVATAR = {"uv_resolution": 32, "depth": 1, "base_channels": 4, "style_dim": 8, "embedding": False, "init_scale": 0.3}
#: the smoke experiment's dataset (tests/test_sweeps.py)
SMOKE_DATA = ["data.generation.num_frames=12", "data.generation.resolution=32", "data.generation.scenes_per_shard=2",
              "data.generation.train.max_frames=2", "data.generation.train.sets_per_frame=1",
              "data.generation.train.views_per_scene=4", "data.generation.eval.max_frames=2"]


def _generation(ckpt, **source):
    return {"source": {"name": "agam", "ckpt": str(ckpt), "background": "white", "center": "centroid", **source},
            "renderer": {"name": "mesh", "soft_silhouette": False}, "num_frames": 12, "seed": 0, "resolution": 24,
            "radius": 2.22, "fov_deg": 29.86,
            "train": {"max_frames": 2, "sets_per_frame": 1, "views_per_scene": 4, "include_poles": True, "jitter": 0.0},
            "eval": {"max_frames": 2, "views": ["front", "back", "left", "right"]}, "scenes_per_shard": 2}


def _save_avatar(path, seed=0, body=BODY):
    """An ``agam`` checkpoint as the system writes it (hyper-parameters + ``avatar.*`` weights)."""
    from moremouse.avatar import build_avatar

    torch.manual_seed(seed)
    avatar = build_avatar(AVATAR, body)
    with torch.no_grad():
        for p in avatar.parameters():
            p.add_(0.01 * torch.randn_like(p))
    state = {f"avatar.{k}": v for k, v in avatar.state_dict().items()}
    torch.save({"state_dict": state, "hyper_parameters": {"avatar": AVATAR, "body": body}, "global_step": 0}, path)
    return path


@pytest.fixture(scope="module")
def ckpt(tmp_path_factory):
    return _save_avatar(tmp_path_factory.mktemp("avatar") / "a.ckpt")


def _source(ckpt, body=BODY, **opts):
    from moremouse.data.generate import build_source

    gen = _generation(ckpt, **opts)
    return build_source(gen, body, {"name": "synthetic", "seed": 0}, "cpu"), gen


@pytest.fixture(scope="module")
def built(ckpt):
    """(source, generation config) built once through build_source (center: centroid)."""
    return _source(ckpt)


def test_render_shapes_ranges_and_determinism(built):
    from moremouse.data.plan import plan_scenes, scene_cameras

    src, gen = built
    spec = plan_scenes(gen)["train"][0]
    cams = scene_cameras(gen, spec)
    out = src.render_scene(spec.frame, cams)
    n = len(cams)
    want = {"rgb": 3, "mask": 1, "depth": 1, "normal": 3, "embedding": 3}
    assert {k: tuple(v.shape) for k, v in out.items()} == {k: (n, 24, 24, c) for k, c in want.items()}
    for k in ("rgb", "mask", "embedding"):
        assert float(out[k].min()) >= 0 and float(out[k].max()) <= 1, k
    hit = out["mask"][..., 0] > 0.5
    assert 0.02 < float(hit.float().mean()) < 0.3  # the mouse is in view, not filling it
    d = out["depth"][..., 0]
    assert float(d[~hit].abs().max()) == 0 and 1.2 < float(d[hit].min()) and float(d[hit].max()) < 3.2
    assert torch.allclose(out["normal"][hit].norm(dim=-1), torch.ones(int(hit.sum())), atol=1e-3)
    assert torch.allclose(out["rgb"][~hit & (out["mask"][..., 0] < 1e-4)], torch.ones(3))  # white background
    assert float(out["embedding"][hit].std(0).min()) > 0.02  # the embedding colours vary over the body
    again = src.render_scene(spec.frame, cams)
    assert all(torch.equal(out[k], again[k]) for k in out)


def test_centred_like_the_mesh_source(built):
    """Ψ_g dropped and centred exactly as MeshBodySource: the Gaussians lie on its scene mesh."""
    from moremouse.data.sources import MeshBodySource

    src = built[0]
    for center in ("centroid", "origin"):
        src.center = center
        mesh = MeshBodySource(src.body, src.poses, None, center=center, embedding_colors=torch.zeros(
            src.body.num_vertices, 3))
        v = mesh.scene_vertices(5)
        g = src.scene_gaussians(5)["means"]
        assert g.shape == (src.num_gaussians, 3)
        # each Gaussian within 10 mm of the mesh (offsets are small at init), bounding boxes agree to 6 mm
        assert float(torch.cdist(g, v).min(1).values.max()) < 10 / 180
        assert float((g.min(0).values - v.min(0).values).abs().max()) < 6 / 180
        assert float((g.max(0).values - v.max(0).values).abs().max()) < 6 / 180
    src.center = "centroid"


def test_images_agree_with_the_mesh_source(built):
    """Same frame, same cameras: the untrained avatar (surfels on the mesh) overlaps the mesh source's
    silhouette, and where both cover a pixel its normal, embedding colour and depth agree."""
    from moremouse.cameras import sphere_rig
    from moremouse.data.sources import MeshBodySource
    from moremouse.registry import build

    src = built[0]
    mesh = MeshBodySource(src.body, src.poses, build("renderer", "mesh"), center="centroid")
    cams = sphere_rig(6, resolution=48)
    a, m = src.render_scene(5, cams), mesh.render_scene(5, cams)
    ha, hm = a["mask"][..., 0] > 0.5, m["mask"][..., 0] > 0.5
    both = ha & hm
    assert float(both.sum() / (ha | hm).sum()) > 0.4  # IoU (0.59 measured; the untrained splats are wider)
    assert float((a["normal"][both] * m["normal"][both]).sum(-1).mean()) > 0.6  # outward normals (0.89)
    assert float((a["embedding"][both] - m["embedding"][both]).abs().mean()) < 0.15  # same colour mapping (0.08)
    assert float((a["depth"][both] - m["depth"][both]).abs().mean()) < 0.06  # scene units (0.02)


def test_resume_rewrites_only_the_missing_shard_and_key_has_sha(ckpt, tmp_path):
    from moremouse.data.generate import DenseViewGenerator, dataset_root, file_sha256

    body, prior = BODY, {"name": "synthetic", "seed": 0}
    gen = _generation(ckpt)
    root = dataset_root(str(tmp_path), gen, body, prior)
    stats = DenseViewGenerator(gen, body, prior, root).run(progress=False)
    assert stats["complete"] and stats["written_shards"] == 2
    settings = json.loads((root / "settings.json").read_text())
    assert settings["generation"]["source"]["ckpt_sha256"] == file_sha256(ckpt)
    manifest = json.loads((root / "manifest.json").read_text())
    assert manifest["splits"]["train"]["fields"] == ["depth", "embedding", "mask", "normal", "rgb"]
    tar = root / "train" / "shard-000000.tar"
    first = tar.read_bytes()
    tar.unlink()
    (root / "manifest.json").unlink()
    stats = DenseViewGenerator(gen, body, prior, root).run(progress=False)
    assert stats["written_shards"] == 1 and stats["skipped_shards"] == 1 and stats["complete"]
    assert tar.read_bytes() == first  # deterministic: the same bytes again
    # the Lightning-predict engine writes the same shards
    from moremouse.data.distributed import run_lightning

    other_root = tmp_path / "lightning"
    run_lightning(DenseViewGenerator(gen, body, prior, other_root), None, devices=1, accelerator="cpu", progress=False)
    assert (other_root / "train" / "shard-000000.tar").read_bytes() == first
    # another avatar -> another dataset folder; the same one -> the same folder
    other = _save_avatar(tmp_path / "b.ckpt", seed=1)
    assert dataset_root(str(tmp_path), _generation(other), body, prior) != root
    assert dataset_root(str(tmp_path), gen, body, prior) == root


def test_changed_checkpoint_refused(ckpt, tmp_path):
    with pytest.raises(ConfigError, match="changed"):
        _source(ckpt, ckpt_sha256="0" * 64)


def test_body_mismatch_and_missing_checkpoint_refused(ckpt, built, tmp_path):
    with pytest.raises(ConfigError) as ei:
        _source(ckpt, body={"name": "procedural", "target_vertices": 400})
    msg = str(ei.value)
    assert "\n" not in msg and "vertices" in msg and "procedural" in msg
    import copy

    from moremouse.avatar.source import check_same_body

    body = built[0].body
    check_same_body(body, BODY, copy.deepcopy(body), "a.ckpt")  # the same body passes
    moved = copy.deepcopy(body)
    moved.rest_vertices = moved.rest_vertices * 1.01  # same counts, another rest shape
    with pytest.raises(ConfigError, match="another rest mesh"):
        check_same_body(body, BODY, moved, "a.ckpt")
    with pytest.raises(InputNotFoundError) as ei:
        _source(tmp_path / "nope.ckpt")
    assert "nope.ckpt" in str(ei.value) and "\n" not in str(ei.value)
    with pytest.raises(ConfigError, match="ckpt must name"):
        _source("")


@pytest.mark.parametrize("data", ["tiny", "paper"])
def test_scene_source_group_composes_and_passes_checks(ckpt, data):
    from hydra import compose, initialize_config_module

    from moremouse.utils.config_checks import check_config

    with initialize_config_module(config_module="moremouse.configs", version_base="1.3"):
        cfg = compose(config_name="render", overrides=[f"data={data}", "scene_source=agam",
                                                       f"data.generation.source.ckpt={ckpt}"])
    src = cfg.data.generation.source
    assert src.name == "agam" and src.center == ("origin" if data == "paper" else "centroid")
    check_config(cfg, ("data", "render"))
    with initialize_config_module(config_module="moremouse.configs", version_base="1.3"):
        bad = compose(config_name="render", overrides=["scene_source=agam", "+data.generation.source.ckpts=x"])
    with pytest.raises(ConfigError, match="ckpts"):
        check_config(bad, ("data", "render"))


# -- the command-line chain (slow: three CLI runs) ---------------------------------------------

AVATAR_TINY = ["avatar_data.synthetic.num_frames=5", "avatar_data.synthetic.image_size=48", "avatar_data.val_frames=1",
               "avatar.uv_resolution=16", "avatar.depth=1", "avatar.base_channels=4", "avatar.style_dim=8",
               "avatar.embedding=false", "body.target_vertices=500", "trainer.val_check_interval=2",
               "checkpoint.every_n_steps=2", "trainer.enable_progress_bar=false", "logger=csv", "trainer.max_steps=2"]
MOREMOUSE_TINY = ["body.target_vertices=500", "stage2=none", "final_eval=false", "trainer.max_steps=2",
                  "trainer.val_check_interval=2", "trainer.enable_progress_bar=false", "checkpoint.every_n_steps=2",
                  "data.sample.input_size=null", "data.loader.batch_size=2", "data.loader.val_scenes=1",
                  "model.patch_size=12", "model.render_resolution=16", "model.renderer.num_samples=8",
                  "eval.preview_scenes=0"]


def _cli(module, args, tmp, cache):
    env = dict(os.environ, MOREMOUSE_CACHE=str(cache), OMP_NUM_THREADS="1")
    env.pop("HYDRA_FULL_ERROR", None)
    return subprocess.run([sys.executable, "-m", f"moremouse.cli.{module}", *args], capture_output=True, text=True,
                          env=env, cwd=tmp, timeout=600)


@pytest.mark.slow
def test_train_avatar_render_dataset_train_moremouse(tmp_path, shared_cache):
    run = tmp_path / "avatar"
    r = _cli("train", ["experiment=agam", *AVATAR_TINY, f"hydra.run.dir={run}"], tmp_path, shared_cache)
    assert r.returncode == 0, (r.stdout[-3000:], r.stderr[-3000:])
    ckpt = run / "checkpoints" / "last.ckpt"
    data_dir = tmp_path / "data"
    common = ["body.target_vertices=500", "scene_source=agam", f"data.generation.source.ckpt={ckpt}", *SMOKE_DATA,
              f"paths.data_dir={data_dir}"]
    r = _cli("render", [*common, f"hydra.run.dir={tmp_path / 'render'}",
                        "progress=false"], tmp_path, shared_cache)
    assert r.returncode == 0, (r.stdout[-3000:], r.stderr[-3000:])
    roots = list(data_dir.glob("dense_view-*"))
    assert len(roots) == 1 and (roots[0] / "manifest.json").is_file()
    r = _cli("train", ["experiment=full", *common, *MOREMOUSE_TINY, f"hydra.run.dir={tmp_path / 'mm'}"], tmp_path,
             shared_cache)
    assert r.returncode == 0, (r.stdout[-3000:], r.stderr[-3000:])
    assert list(data_dir.glob("dense_view-*")) == roots  # trained on the rendered avatar dataset, not a new one
    last = torch.load(tmp_path / "mm" / "checkpoints" / "last.ckpt", weights_only=True)
    assert last["global_step"] == 2
    # a missing checkpoint is one line, no traceback
    r = _cli("render", ["scene_source=agam", f"data.generation.source.ckpt={tmp_path / 'missing.ckpt'}",
                        f"paths.data_dir={data_dir}", f"hydra.run.dir={tmp_path / 'bad'}"], tmp_path, shared_cache)
    assert r.returncode != 0 and "missing.ckpt" in r.stderr and "Traceback" not in r.stderr
