"""Every experiment file composes and trains one step of both stages through a real
``moremouse-train -m experiment=glob(...)`` multirun; a ``moremouse-render -m data.shard_range=...``
multirun writes the same dataset as one run; the paper configs instantiate with the paper's shapes."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from hydra import compose, initialize_config_module
import torch
from omegaconf import OmegaConf

EXPERIMENT_DIR = Path(__file__).resolve().parents[1] / "configs" / "experiment"
EXPERIMENTS = sorted(p.stem for p in EXPERIMENT_DIR.glob("*.yaml"))


def _one_stage(name):
    """True when the experiment's defaults pick ``stage2: none`` (e.g. triplane_gs_*: Gaussian
    splatting, no NeRF samples, no DMTet stage). Those are composed here; their own tests train
    them through the CLI (tests/test_triplane_gs.py)."""
    defaults = OmegaConf.load(EXPERIMENT_DIR / f"{name}.yaml").get("defaults") or []
    return any(OmegaConf.is_dict(d) and d.get("override /stage2") == "none" for d in defaults)


#: the two-stage (NeRF, then DMTet) experiments that the multiruns below train
TWO_STAGE = [e for e in EXPERIMENTS if not _one_stage(e)]


def _compose(overrides):
    with initialize_config_module(config_module="moremouse.configs", version_base="1.3"):
        return compose(config_name="train", overrides=overrides, return_hydra_config=True)


def _resolve(cfg):
    # ${hydra:runtime.output_dir} only exists inside a Hydra run: point paths at a fixed folder
    cfg.paths.output_dir = "/tmp/moremouse-sweep"
    OmegaConf.resolve(cfg)
    return cfg


def _all_keys(node):
    if isinstance(node, dict):
        return set(node) | set().union(*(_all_keys(v) for v in node.values()))
    if isinstance(node, list):
        return set().union(*(_all_keys(v) for v in node)) if node else set()
    return set()


@pytest.mark.parametrize("experiment", EXPERIMENTS)
def test_experiment_composes(experiment):
    cfg = _compose([f"experiment={experiment}"])
    assert cfg.experiment_name == experiment
    for key in ("body", "data", "model", "loss", "optim", "trainer", "logger", "paths", "eval"):
        assert key in cfg, key
    cfg = _resolve(cfg)
    ours = {k: v for k, v in OmegaConf.to_container(cfg).items() if k != "hydra"}  # Hydra's launcher uses _target_
    assert "_target_" not in _all_keys(ours)


def test_ablation_pair_differs_only_in_embedding():
    full = _resolve(_compose(["experiment=full"]))
    ablation = _resolve(_compose(["experiment=no_embedding"]))
    assert full.model.field.embedding_channels == 3 and ablation.model.field.embedding_channels == 0
    assert "embedding" in full.loss.terms.mse.channels
    assert "embedding" not in ablation.loss.terms.mse.channels
    assert full.data == ablation.data and full.optim == ablation.optim
    assert {k: v.weight for k, v in full.loss.terms.items()} == {k: v.weight for k, v in ablation.loss.terms.items()}
    full.model.field.embedding_channels = 0
    assert full.model == ablation.model


def test_paper_config_shapes():
    cfg = _resolve(_compose(["experiment=paper_full"]))
    assert cfg.model.encoder.name == "dinov2"
    assert cfg.model.decoder.plane_size == 64 and cfg.model.decoder.channels == 512
    assert cfg.model.decoder.num_layers == 12
    assert cfg.model.renderer.num_samples == 128 and cfg.model.renderer.radius == 0.87
    assert cfg.optim.lr == 1.0e-5 and cfg.optim.warmup_steps == 3000
    lw = {k: v.weight for k, v in cfg.loss.terms.items()}
    assert lw == {"mse": 1.0, "lpips": 1.0, "mask_bce": 0.3, "smooth_l1": 0.2, "depth": 0.2}
    assert cfg.trainer.strategy == "ddp_find_unused_parameters_true"  # stage 1 leaves the deformation head unused
    assert cfg.body.name == "mammal"


@pytest.mark.slow
def test_paper_system_instantiates_with_paper_shapes():
    """Build the paper-scale LightningModule with its whole objective (random-init encoder; the
    LPIPS trunk explicitly random since the ImageNet weights are not available offline) and check
    its parameter shapes (the reduced-resolution paper forward runs in tests/test_models*.py)."""
    from moremouse.registry import build

    cfg = _resolve(_compose(["experiment=paper_full", "model.encoder.pretrained=null",
                             "loss.terms.lpips.allow_random_trunk=true"]))
    system = build("system", cfg.system, model=cfg.model, loss=cfg.loss, optim=cfg.optim)
    counts = system.net.num_parameters()
    assert counts["encoder"] > 80e6  # dinov2-base: ~86M
    assert counts["total"] > counts["encoder"] + 30e6  # 12-layer 512-wide triplane transformer
    assert tuple(system.net.decoder.tokens.shape) == (1, 3 * 64 * 64, 512)  # triplane tokens 3x64x64, 512 ch
    assert system.net.decoder.out_channels == 80
    assert set(system.criterion.terms) == {"mse", "lpips", "mask_bce", "smooth_l1", "depth"}
    assert system.patch_size == 64 and system.rays_per_view is None  # LPIPS trains on random crops


# -- real multiruns (Hydra -m, one process, every job through the CLI's whole path) ------------

#: the smoke experiment's dataset (a few 32-px scenes); the same keys exist in data/tiny and data/paper
SMOKE_DATA = ["data.generation.num_frames=12", "data.generation.resolution=32", "data.generation.scenes_per_shard=2",
              "data.generation.train.max_frames=2", "data.generation.train.sets_per_frame=1",
              "data.generation.train.views_per_scene=4", "data.generation.eval.max_frames=2"]
#: one step of each stage (NeRF, then DMTet on a 16-cell grid), a small final evaluation
ONE_STEP = ["trainer.max_steps=1", "stage2.trainer.max_steps=1", "stage2.model.renderer.grid_resolution=16",
            "stage2.model.renderer.export_resolution=16", "eval.hull_resolution=24", "eval.preview_scenes=1",
            "data.loader.val_scenes=1", "data.loader.num_workers=0", "model.renderer.num_samples=8"]
#: the CPU experiments with their tiny model: 12-px training patches, 16-px validation renders
TINY = ["model.patch_size=12", "model.render_resolution=16", "stage2.model.render_resolution=16"]
#: the paper experiments at CPU size. Their model stays the paper's kinds (random-init DINOv2, triplane
#: transformer, 10-layer multi-head field, LPIPS in the loss with a random trunk since AlexNet's weights
#: cannot be downloaded) with small widths; the procedural mouse replaces MAMMAL (its geodesic
#: embedding alone takes ~2 min) and trainer=cpu replaces DDP. Keys a tiny model lacks are set with
#: ``++``: Hydra composes a multirun's config once without the swept experiment. 32-px renders:
#: AlexNet needs at least 31 px.
PAPER_CPU = ["body=procedural", "trainer=cpu", "data.loader.batch_size=2", "++model.encoder.pretrained=null",
             "++model.encoder.config={hidden_size:32,num_hidden_layers:1,num_attention_heads:2}",
             "model.decoder.plane_size=8", "model.decoder.channels=32", "model.decoder.num_layers=1",
             "model.decoder.num_heads=2", "model.decoder.head_dim=16", "++model.decoder.cross_attention_dim=32",
             "model.patch_size=32", "model.patch_stride=1", "model.render_resolution=32",
             "stage2.model.render_resolution=32", "loss.terms.lpips.allow_random_trunk=true"]
#: every two-stage experiment file lands in exactly one of the two sweeps
SWEEPS = {"cpu": (",".join(e for e in TWO_STAGE if not e.startswith("paper_")), TINY),
          "paper": (",".join(e for e in TWO_STAGE if e.startswith("paper_")), PAPER_CPU)}


def _cli(module, args, tmp, cache):
    env = dict(os.environ, MOREMOUSE_CACHE=str(cache), OMP_NUM_THREADS="1")
    env.pop("HYDRA_FULL_ERROR", None)
    r = subprocess.run([sys.executable, "-m", f"moremouse.cli.{module}", *args], capture_output=True, text=True,
                       env=env, cwd=tmp, timeout=600)
    assert r.returncode == 0, (r.stdout[-3000:], r.stderr[-4000:])
    return r


@pytest.fixture(scope="module")
def train_sweep(tmp_path_factory, shared_cache):
    """{experiment: its job folder} of the two multiruns (the jobs' own config.yaml names them)."""
    tmp = tmp_path_factory.mktemp("sweep")
    jobs = {}
    for name, (glob, extra) in SWEEPS.items():
        sweep = tmp / name
        r = _cli("train", ["-m", f"experiment={glob}", *SMOKE_DATA, *ONE_STEP, *extra, f"hydra.sweep.dir={sweep}"],
                 tmp, shared_cache)
        dirs = sorted((p for p in sweep.iterdir() if p.is_dir()), key=lambda p: int(p.name))
        assert [p.name for p in dirs] == [str(i) for i in range(len(dirs))] and dirs
        assert r.stdout.count("[train] stage1_s=") == len(dirs) and r.stdout.count("[eval] wrote ") == len(dirs)
        for d in dirs:
            name = OmegaConf.load(d / "config.yaml").experiment_name
            assert name not in jobs, f"{name} ran twice"
            jobs[name] = d
    return jobs


@pytest.mark.slow
def test_multirun_covers_every_experiment_file(train_sweep):
    assert sorted(train_sweep) == TWO_STAGE and len(TWO_STAGE) >= 5


@pytest.mark.slow
@pytest.mark.parametrize("experiment", TWO_STAGE)
def test_multirun_job_trained_both_stages(train_sweep, experiment):
    run = train_sweep[experiment]
    cfg = OmegaConf.load(run / "config.yaml")
    s1 = torch.load(run / "checkpoints" / "last.ckpt", weights_only=True)
    s2 = torch.load(run / "stage2" / "checkpoints" / "last.ckpt", weights_only=True)
    assert s1["global_step"] == 1 and s2["global_step"] == 1
    hp1, hp2 = s1["hyper_parameters"], s2["hyper_parameters"]
    assert hp1["model"]["renderer"]["name"] == "nerf" and hp2["model"]["renderer"]["name"] == "dmtet"
    assert hp2["model"]["renderer"]["grid_resolution"] == 16
    # the job trained its own experiment's model and objective, not a neighbour's
    emb = 0 if "no_embedding" in experiment else 3
    assert hp1["model"]["field"]["embedding_channels"] == emb == cfg.model.field.embedding_channels
    assert ("embedding" in hp1["loss"]["terms"]["mse"]["channels"]) == (emb > 0)
    paper = experiment.startswith("paper_")
    assert hp1["model"]["encoder"]["name"] == ("dinov2" if paper else "vit_tiny")
    assert hp1["model"]["decoder"]["num_layers"] == (1 if paper else 2)
    assert hp2["model"]["renderer"]["sdf_bias"] == (-4.0 if paper else -3.0)  # stage2/paper vs stage2/tiny
    assert (hp1["loss"]["terms"]["lpips"]["weight"] > 0) == paper
    finite = [torch.isfinite(v).all() for v in s2["state_dict"].values() if v.is_floating_point()]
    assert finite and all(finite)
    summary = json.loads((run / "eval" / "summary.json").read_text())
    assert summary["psnr"] > 0 and 0 <= summary["iou"] <= 1
    assert {"moremouse", "moremouse_nerf", "template"} <= set(json.loads((run / "eval" / "all_methods.json").read_text()))


def _dataset_files(root: Path):
    """{relative path: bytes} of a dataset folder; shard indices without their write time."""
    out = {}
    for p in sorted(root.rglob("*")):
        if p.is_file():
            data = p.read_bytes()
            if p.suffix == ".json" and p.name.startswith("shard-"):
                doc = json.loads(data)
                assert doc.pop("written")
                data = json.dumps(doc, sort_keys=True).encode()
            out[str(p.relative_to(root))] = data
    return out


@pytest.mark.slow
def test_render_shard_range_multirun_equals_one_run(tmp_path, shared_cache):
    """``moremouse-render -m data.shard_range=[0,2],[2,3]``: the first job leaves the dataset
    incomplete (no manifest), the second completes it; the shards, manifest and settings are those
    of a single run byte for byte (shard indices up to their write time)."""
    common = [*(o for o in SMOKE_DATA if "sets_per_frame" not in o), "preview_scenes=1", "progress=false"]
    _cli("render", ["-m", "data.shard_range=[0,2],[2,3]", *common, f"paths.data_dir={tmp_path / 'multi'}",
                    f"hydra.sweep.dir={tmp_path / 'sweep'}"], tmp_path, shared_cache)
    first, second = (json.loads((tmp_path / "sweep" / j / "render_stats.json").read_text()) for j in ("0", "1"))
    assert (first["complete"], first["written_shards"], first["written_scenes"]) == (False, 2, 4)
    assert (second["complete"], second["written_shards"], second["written_scenes"]) == (True, 1, 2)
    assert "preview" not in first and Path(second["preview"]).is_file()
    _cli("render", [*common, f"paths.data_dir={tmp_path / 'single'}", f"hydra.run.dir={tmp_path / 'run'}"],
         tmp_path, shared_cache)
    single = json.loads((tmp_path / "run" / "render_stats.json").read_text())
    assert single["complete"] and single["written_shards"] == 3 and first["root"] == second["root"]
    multi_root, single_root = Path(first["root"]), Path(single["root"])
    assert multi_root.name == single_root.name  # same settings hash
    a, b = _dataset_files(multi_root), _dataset_files(single_root)
    assert sorted(a) == sorted(b) and len([k for k in a if k.endswith(".tar")]) == 3
    assert "manifest.json" in a and "settings.json" in a
    assert [k for k in a if a[k] != b[k]] == []
