"""``moremouse-train-pose``: train and score the pose estimator (docs/pose.md).

    moremouse-train-pose                              # the embedded default, minutes on a CPU
    moremouse-train-pose train.steps=500 out=runs/pose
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
    from ..pose.run import dataclass_from, run_pose_training, write_json
    from ..utils.config import plain_dict

    out = Path(cfg.get("out") or cfg.paths.output_dir)
    gen, body, prior = resolve_generation(cfg.data.generation), plain_dict(cfg.body), plain_dict(cfg.pose_prior)
    ecfg = dataclass_from(PoseEvalConfig, cfg.get("eval"), "eval")   # checked before the training
    res = run_pose_training({k: cfg.get(k) for k in ("estimator", "bank", "train", "extra_sources")}, gen, body, prior, out,
                            progress=bool(cfg.progress), val_frames=ecfg.max_frames)
    report = evaluate_all(res["net"], res["body"], res["source"], gen, body, prior, res["bank"], ecfg, res["spec"],
                          res["center"], res["mm_to_unit"], bool(cfg.progress))
    write_json(out / "pose_eval.json", report)
    (out / "pose_eval.md").write_text(report_markdown(report))
    print(report_markdown(report))
    print(f"pose estimator: {out / 'pose_estimator.pt'} ({res['seconds']} s of training)")
    return {"out": str(out), "seconds": res["seconds"], "report": report}


#: console-script entry point (Hydra main over configs/train_pose.yaml)
main = hydra_entry("train_pose")(run)

if __name__ == "__main__":
    main()
