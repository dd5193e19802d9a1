"""Resumable, sharded generation of the dense-view dataset.

One process writes every pending shard by default; ``shard_range`` restricts a process to a
slice of the global shard list (Hydra multirun), and :mod:`moremouse.data.distributed` spreads
the pending shards over Lightning DDP ranks. Complete shards are never rewritten.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any, Callable, Dict, List, Optional, Sequence, Tuple


from ..errors import ConfigError, InputNotFoundError, RunDirError
from ..utils.config import plain_dict
from ..utils.output_folders import claim_settings, differing_keys, read_record, refuse_other_settings
from .plan import SPLITS, SceneSpec, config_hash, plan_scenes, scene_cameras, select_range, shard_table
from .shards import FORMAT, read_shard_index, remove_stale_temps, shard_complete, write_manifest, write_shard

#: file in the dataset root recording the settings it is generated with (resumes must match)
SETTINGS_NAME = "settings.json"


def file_sha256(path: Any, what: str = "data.generation.source.ckpt") -> str:
    """Hex sha256 of a file (one-line :class:`InputNotFoundError` naming ``what`` when it is missing)."""
    import hashlib

    p = Path(str(path)).expanduser()
    if not p.is_file():
        raise InputNotFoundError(f"{what}: file not found: {p}")
    h = hashlib.sha256()
    with open(p, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def resolve_generation(generation: Any) -> Dict[str, Any]:
    """The ``generation`` config with its source's checkpoint identity: a source with a ``ckpt`` option
    (the ``agam`` avatar) gets ``ckpt_sha256``, the file's sha256, so the dataset hash, ``settings.json``
    and the manifest change with the checkpoint's content (another avatar never reuses a dataset)."""
    gen = plain_dict(generation)
    src = dict(gen.get("source") or {})
    if "ckpt" not in src:
        return gen
    if not src["ckpt"]:
        raise ConfigError("data.generation.source.ckpt must name a checkpoint file")
    digest = file_sha256(src["ckpt"])
    if src.get("ckpt_sha256") not in (None, digest):
        raise ConfigError(f"data.generation.source.ckpt_sha256 {src['ckpt_sha256']} is not the sha256 of "
                          f"{src['ckpt']} ({digest})")
    gen["source"] = {**src, "ckpt_sha256": digest}
    return gen


def dataset_root(data_dir: str, generation: Dict[str, Any], body: Dict[str, Any], pose_prior: Dict[str, Any]) -> Path:
    """``<data_dir>/dense_view-<hash>``: the hash covers everything that changes the pixels (a source
    checkpoint by its sha256, :func:`resolve_generation`)."""
    gen = resolve_generation(generation)
    return Path(data_dir).expanduser() / f"dense_view-{config_hash(gen, body, pose_prior)}"


class DenseViewGenerator:
    """Plans the scenes and writes shards; heavy components are built only when a shard is due.

    Args:
        generation: the ``data.generation`` config (see configs/data/tiny.yaml).
        body, pose_prior: registry configs ``{name: key, ...}``.
        root: dataset folder.
        source: an already built scene source (tests, the distributed engine); else built from
            ``generation.source`` on first use.
    """

    def __init__(self, generation: Any, body: Any, pose_prior: Any, root: Path, source=None,
                 device: Optional[str] = None) -> None:
        self.gen, self.body_cfg, self.prior_cfg = resolve_generation(generation), plain_dict(body), plain_dict(pose_prior)
        self.root = Path(root)
        self._source = source
        self.device = device
        self.plan = plan_scenes(self.gen)
        self.table = shard_table(self.plan, int(self.gen.get("scenes_per_shard", 32)))

    # -- components ---------------------------------------------------------------------------
    @property
    def source(self):
        if self._source is None:
            self._source = build_source(self.gen, self.body_cfg, self.prior_cfg, self.device)
        return self._source

    # -- shards -------------------------------------------------------------------------------
    def split_dir(self, split: str) -> Path:
        return self.root / split

    def settings(self) -> Dict[str, Any]:
        """Everything that determines the dataset's content (recorded in ``settings.json``)."""
        return {"format": FORMAT, "generation": self.gen, "body": self.body_cfg, "pose_prior": self.prior_cfg}

    def claim_root(self) -> None:
        """Record the settings in ``root/settings.json`` or, when the root already holds a dataset,
        refuse other settings (naming the keys): its shards would pass as complete and the manifest
        would be rewritten with settings its shards were not made with. Folders made before the
        record existed are compared with their manifest."""
        if self.root.is_dir() and any(self.root.iterdir()) and not any(
                (self.root / name).exists() for name in (SETTINGS_NAME, "manifest.json", *SPLITS)):
            raise RunDirError(f"{self.root} already holds something that is not a dense-view dataset; choose an "
                              "empty folder for data.root")
        manifest = self.root / "manifest.json"
        legacy = None
        if manifest.is_file() and not (self.root / SETTINGS_NAME).exists():
            doc = read_record(manifest, "dense-view manifest")
            legacy = {k: doc.get(k) for k in ("format", "generation", "body", "pose_prior")}
        claim_settings(self.root / SETTINGS_NAME, self.settings(), "dense-view dataset", self.root, legacy=legacy)

    def is_complete(self, gid: int) -> bool:
        split, j, specs = self.table[gid]
        return shard_complete(self.split_dir(split), j, [s.key for s in specs])

    def pending(self, shard_range: Optional[Sequence[int]] = None) -> List[int]:
        return [g for g in select_range(len(self.table), shard_range) if not self.is_complete(g)]

    def render(self, spec: SceneSpec) -> dict:
        cams = scene_cameras(self.gen, spec)
        views = self.source.render_scene(spec.frame, cams)
        meta = {"key": spec.key, "split": spec.split, "frame": spec.frame, "set": spec.set,
                "seed": spec.seed, "cameras": cams.to_dict()}
        return {"key": spec.key, "meta": meta, "views": {k: v.numpy() for k, v in views.items()}}

    def write(self, gid: int, on_scene: Optional[Callable[[], None]] = None) -> dict:
        """Render and write global shard ``gid`` (temp + rename; stale temps of it removed);
        ``on_scene`` is called after each rendered scene (progress)."""
        split, j, specs = self.table[gid]
        remove_stale_temps(self.split_dir(split), j)
        scenes = []
        for s in specs:
            scenes.append(self.render(s))
            if on_scene is not None:
                on_scene()
        return write_shard(self.split_dir(split), j, scenes)

    def run(self, shard_range: Optional[Sequence[int]] = None, progress: bool = True) -> Dict[str, Any]:
        """Write every pending shard in range; then the manifest if the whole dataset is done."""
        from tqdm import tqdm

        t0 = time.time()
        self.claim_root()
        todo = self.pending(shard_range)
        n_sel = len(select_range(len(self.table), shard_range))
        scenes = sum(len(self.table[g][2]) for g in todo)
        bar = tqdm(total=scenes, unit="scene", desc=f"dense-view -> {self.root.name}", disable=not progress)
        for g in todo:
            self.write(g, on_scene=lambda: bar.update(1))
        bar.close()
        done = self.finalize()
        return {"root": str(self.root), "written_shards": len(todo), "skipped_shards": n_sel - len(todo),
                "written_scenes": scenes, "complete": done, "seconds": round(time.time() - t0, 3)}

    def finalize(self) -> bool:
        """Write ``manifest.json`` once every planned shard is complete (idempotent)."""
        if any(not self.is_complete(g) for g in range(len(self.table))):
            return False
        splits: Dict[str, Any] = {}
        for split in SPLITS:
            rows = [(j, specs) for s, j, specs in self.table if s == split]
            docs = [read_shard_index(self.split_dir(split), j) for j, _ in rows]
            splits[split] = {"num_scenes": sum(len(sp) for _, sp in rows),
                             "num_views": docs[0]["scenes"][0]["num_views"] if docs else 0,
                             "fields": docs[0]["scenes"][0]["fields"] if docs else [],
                             "shards": [{"index": j, "tar": d["tar"], "size": d["size"], "scenes": len(sp)}
                                        for (j, sp), d in zip(rows, docs)]}
        write_manifest(self.root, {"format": FORMAT, "generation": self.gen, "body": self.body_cfg,
                                   "pose_prior": self.prior_cfg, "splits": splits})
        return True


def build_source(gen: Dict[str, Any], body_cfg: Dict[str, Any], prior_cfg: Dict[str, Any],
                 device: Optional[str] = None):
    """Body model, pose sequence, renderer -> the configured scene source."""
    import torch

    from ..registry import build_from_cfg

    body = build_from_cfg("body", body_cfg)
    prior = build_from_cfg("pose_prior", prior_cfg, body=body)
    poses = prior.sample_sequence(int(gen["num_frames"]))
    renderer = build_from_cfg("renderer", gen.get("renderer") or {"name": "mesh"})
    src_cfg = dict(gen.get("source") or {"name": "mesh_body"})
    source = build_from_cfg("scene_source", src_cfg, body=body, poses=poses, renderer=renderer)
    dev = device or ("cuda" if torch.cuda.is_available() else "cpu")
    return source.to(dev) if hasattr(source, "to") else source


def check_existing(root: Path, generation: Dict[str, Any], body: Dict[str, Any], pose_prior: Dict[str, Any]) -> None:
    """Refuse a complete dataset at ``root`` that was made with other settings than the config's
    (a fixed ``data.root`` would otherwise train or evaluate on other data than configured)."""
    from .shards import read_manifest

    doc = read_manifest(root)
    new = {"generation": generation, "body": body, "pose_prior": pose_prior}
    refuse_other_settings(root, "dense-view dataset", differing_keys(doc, new, new.keys()))


def ensure_dataset(data: Any, body: Any, pose_prior: Any, data_dir: Optional[str] = None,
                   progress: bool = True) -> Tuple[Path, Optional[Dict[str, Any]]]:
    """Root of the dataset described by ``data`` (generating it first if incomplete).

    Returns (root, run stats or None when the manifest already existed)."""
    data = plain_dict(data)
    gen = resolve_generation(data["generation"])
    root = Path(data["root"]) if data.get("root") else dataset_root(data_dir or ".", gen, plain_dict(body),
                                                                    plain_dict(pose_prior))
    if (root / "manifest.json").is_file():
        check_existing(root, gen, plain_dict(body), plain_dict(pose_prior))
        return root, None
    stats = DenseViewGenerator(gen, body, pose_prior, root).run(progress=progress)
    return root, stats
