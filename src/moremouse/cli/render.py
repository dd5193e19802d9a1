"""``moremouse-render``: generate the dense-view train and eval sets (resumable, sharded) and a
preview grid. Examples::

    moremouse-render                                  # data/tiny.yaml into ${paths.data_dir}
    moremouse-render data=paper data.root=/big/disk/dense_view
    moremouse-render -m data.shard_range=[0,400],[400,800]    # Hydra multirun over shard ranges
    moremouse-render data.engine.name=lightning data.engine.devices=4 data.engine.accelerator=gpu
"""

from __future__ import annotations

import json
import logging
from pathlib import Path

from omegaconf import DictConfig

from ..errors import ConfigError
from ._hydra import hydra_entry

log = logging.getLogger("moremouse.render")


def render_dataset(cfg: DictConfig) -> dict:
    from ..data.generate import DenseViewGenerator, dataset_root
    from ..utils.config import plain_dict
    from ..utils.config_checks import check_config

    check_config(cfg, ("data", "render"))
    data = plain_dict(cfg.data)
    body, prior = plain_dict(cfg.body), plain_dict(cfg.pose_prior)
    root = Path(data["root"]) if data.get("root") else dataset_root(str(cfg.paths.data_dir), data["generation"],
                                                                     body, prior)
    gen = DenseViewGenerator(data["generation"], body, prior, root)
    engine = dict(data.get("engine") or {"name": "single"})
    if engine.get("name", "single") == "single":
        stats = gen.run(data.get("shard_range"), progress=bool(cfg.get("progress", True)))
    elif engine["name"] == "lightning":
        from ..data.distributed import run_lightning

        stats = run_lightning(gen, data.get("shard_range"), devices=engine.get("devices", 1),
                              accelerator=engine.get("accelerator", "auto"), num_nodes=int(engine.get("num_nodes", 1)),
                              progress=bool(cfg.get("progress", True)))
    else:
        raise ConfigError(f"data.engine.name must be 'single' or 'lightning', got {engine['name']!r}")
    stats["scenes"] = {s: len(v) for s, v in gen.plan.items()}
    return stats


@hydra_entry("render")
def main_fn(cfg: DictConfig) -> None:
    """Generate the dense-view dataset described by ``data`` and write a preview grid."""
    from ..data.preview import write_preview
    from ..data.shards import ShardReader

    stats = render_dataset(cfg)
    out_dir = Path(str(cfg.paths.output_dir))
    n_prev = int(cfg.get("preview_scenes", 4))
    if n_prev > 0 and stats["complete"]:
        stats["preview"] = str(write_preview(out_dir / "preview.png", ShardReader(Path(stats["root"]) / "train"), n_prev))
    (out_dir / "render_stats.json").write_text(json.dumps(stats, indent=1))
    state = "complete" if stats["complete"] else "incomplete (other shard ranges still pending)"
    print(f"dense-view dataset {state}: {stats['root']}\n"
          f"  wrote {stats['written_shards']} shard(s) / {stats.get('written_scenes', stats.get('written_scenes_this_rank'))} "
          f"scene(s), skipped {stats.get('skipped_shards', 0)} complete shard(s) in {stats['seconds']:.1f} s\n"
          f"  scenes: {stats['scenes']}" + (f"\n  preview: {stats['preview']}" if "preview" in stats else ""))


main = main_fn

if __name__ == "__main__":
    main()
