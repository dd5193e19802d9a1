"""``moremouse-train-pose``: train and score the pose estimator (docs/pose.md).

    moremouse-train-pose                              # the embedded default, minutes on a CPU
    moremouse-train-pose train.steps=500 out=runs/pose
    moremouse-train-pose ckpt_path=released eval.silhouette_fit_every=1   # score an estimator, no training
"""

from __future__ import annotations

import logging
from pathlib import Path

from omegaconf import DictConfig

from ._hydra import hydra_entry

log = logging.getLogger("moremouse")


def run(cfg: DictConfig) -> dict:
    from ..data.generate import resolve_generation
    from ..evaluation.pose_eval import PoseEvalConfig, evaluate_all, report_markdown
    from ..pose.run import run_pose_training, write_json
    from ..utils.config import dataclass_from
    from ..utils.config import plain_dict

    out = Path(cfg.get("out") or cfg.paths.output_dir)
    gen, body, prior = resolve_generation(cfg.data.generation), plain_dict(cfg.body), plain_dict(cfg.pose_prior)
    ecfg = dataclass_from(PoseEvalConfig, cfg.get("eval"), "eval")   # checked before the training
    if cfg.get("ckpt_path"):
        res = _loaded(str(cfg.ckpt_path), gen, body, prior, cfg)
    else:
        res = run_pose_training({k: cfg.get(k) for k in ("estimator", "bank", "train", "extra_sources")}, gen, body,
                                prior, out, progress=bool(cfg.progress), val_frames=ecfg.max_frames)
    report = evaluate_all(res["net"], res["body"], res["source"], gen, body, prior, res["bank"], ecfg, res["spec"],
                          res["center"], res["mm_to_unit"], bool(cfg.progress))
    write_json(out / "pose_eval.json", report)
    (out / "pose_eval.md").write_text(report_markdown(report))
    print(report_markdown(report))
    if not cfg.get("ckpt_path"):
        print(f"pose estimator: {out / 'pose_estimator.pt'} ({res['seconds']} s of training)")
    return {"out": str(out), "seconds": res["seconds"], "report": report}


def _loaded(path: str, gen, body, prior, cfg) -> dict:
    """An existing estimator (``released`` = the shipped one) with the bank it is compared on."""
    from ..data.generate import build_source
    from ..errors import ConfigError
    from ..pose.bank import BankSpec, load_or_build_bank
    from ..pose.checkpoint import default_pose_checkpoint, load_pose_estimator
    from ..utils.config import dataclass_from

    est = load_pose_estimator(default_pose_checkpoint() if path == "released" else path)
    source = build_source(gen, body, prior, "cpu")
    if est.body.num_vertices != source.body.num_vertices:
        raise ConfigError(f"the estimator {path} was trained for a body of {est.body.num_vertices} vertices, "
                          f"the configured body has {source.body.num_vertices}")
    spec = dataclass_from(BankSpec, cfg.get("bank"), "bank")
    bank = load_or_build_bank(gen, body, prior, spec, source, bool(cfg.progress))
    return {"net": est.net, "body": source.body, "source": source, "bank": bank, "spec": spec, "center": est.center,
            "mm_to_unit": est.mm_to_unit, "seconds": 0.0}


#: console-script entry point (Hydra main over configs/train_pose.yaml)
main = hydra_entry("train_pose")(run)

if __name__ == "__main__":
    main()
