"""``moremouse-export-eval``: write the evaluation inputs and cameras for a method run elsewhere.

    moremouse-export-eval out=EXPORT                          # the `data` config's dataset (generated if absent)
    moremouse-export-eval data_root=/data/dense_view-xxxx out=EXPORT eval.max_scenes=8 eval.resolution=128

Writes ``EXPORT/manifest.json`` and per scene ``scene_SSSS/{input.png, input_mask.png,
input_rgba.png, input.npz, cameras.json}`` (layout: ``docs/methods.md``). Render every target
view into a folder with a copy of the manifest, then score it with ``moremouse-eval
methods.ext='{name: external_renders, root: RENDERS}'`` and the same data and eval settings.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any, Dict

from omegaconf import DictConfig

from ..errors import InputNotFoundError
from ..utils.config_checks import check_config
from ..utils.output_folders import refuse_nonempty
from ._hydra import hydra_entry

log = logging.getLogger("moremouse.export_eval")


def run(cfg: DictConfig) -> Dict[str, Any]:
    from ..data.generate import ensure_dataset
    from ..evaluation import EvalConfig
    from ..evaluation.export import export_eval

    check_config(cfg, ("data", "eval"))
    out = refuse_nonempty(Path(cfg.get("out") or cfg.paths.output_dir), bool(cfg.get("overwrite", False)),
                          "export")
    if cfg.get("data_root"):
        root = Path(cfg.data_root)
        if not (root / "manifest.json").is_file():
            raise InputNotFoundError(f"data_root {root} has no manifest.json (not a dense-view dataset)")
    else:
        root, _ = ensure_dataset(cfg.data, cfg.body, cfg.pose_prior, str(cfg.paths.data_dir))
    doc = export_eval(str(root), out, EvalConfig.from_any(cfg.eval))
    h, w = doc["target_size"]
    print(f"exported {doc['num_scenes']} scenes ({sum(len(s['target_views']) for s in doc['scenes'])} target views "
          f"at {w}x{h}, dataset {doc['dataset_id']}) to {out}")
    return doc


#: console-script entry point (Hydra main over configs/export_eval.yaml)
main = hydra_entry("export_eval")(run)

if __name__ == "__main__":
    main()
