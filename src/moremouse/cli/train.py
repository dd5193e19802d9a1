"""``moremouse-train``: train MoReMouse (Lightning), then evaluate on the held-out frames.

    moremouse-train experiment=full             # embedded default: procedural mouse, tiny model, CPU
    moremouse-train experiment=no_embedding     # the paper's ablation
    moremouse-train experiment=paper_full       # paper shapes / data / schedule on GPUs (DDP)
    moremouse-train ckpt_path=RUN/checkpoints/last.ckpt   # resume that run in its own folder

Writes into the run directory: checkpoints/ (every N steps + last.ckpt), csv/version_0/metrics.csv,
val_images/*.png (input | predicted novel views | ground truth, RGB and embedding), and
eval/summary.json + eval/summary.md (+ results.csv/.png, qualitative.png, per_view.csv; the model is
also scored with blank and shuffled inputs and flagged input-blind when it does not beat them).
"""

from __future__ import annotations

import logging
import time
from pathlib import Path

from omegaconf import DictConfig, OmegaConf

from ._hydra import hydra_entry

log = logging.getLogger("moremouse.train")


def resolve_run_dir(cfg: DictConfig) -> Path:
    """The run folder: Hydra's, or — when resuming — the folder of the checkpoint's run.

    A new run refuses a folder that already holds checkpoints: training there would interleave
    two runs' checkpoints (Lightning versions the names) and overwrite the first run's logs.
    """
    if cfg.get("ckpt_path"):
        ckpt = Path(cfg.ckpt_path)
        if not ckpt.is_file():
            raise FileNotFoundError(f"ckpt_path not found: {ckpt}")
        if ckpt.parent.name == "checkpoints":
            return ckpt.parent.parent
    run_dir = Path(cfg.paths.output_dir)
    if not cfg.get("ckpt_path") and any((run_dir / "checkpoints").glob("*.ckpt")):
        raise FileExistsError(f"run directory {run_dir} already holds the checkpoints of a run: resume it with "
                              f"ckpt_path={run_dir / 'checkpoints' / 'last.ckpt'}, or train into a new folder "
                              "(hydra.run.dir=...)")
    return run_dir


def run(cfg: DictConfig) -> dict:
    import lightning as L
    import torch

    from ..baselines import MoReMouseMethod, build_methods, scene_context
    from ..evaluation import EvalConfig, evaluate_methods, write_evaluation
    from ..registry import build, build_from_cfg
    from ..systems.factory import build_trainer

    L.seed_everything(int(cfg.seed), workers=True)
    run_dir = resolve_run_dir(cfg)
    run_dir.mkdir(parents=True, exist_ok=True)
    OmegaConf.save(cfg, run_dir / "config.yaml", resolve=False)
    dm = build_from_cfg("dataset", {"name": cfg.data.name}, data=cfg.data, body=cfg.body, pose_prior=cfg.pose_prior,
                        data_dir=str(cfg.paths.data_dir))
    t0 = time.perf_counter()
    dm.prepare_data()
    log.info("dense-view dataset ready at %s (%.1f s)", dm.root, time.perf_counter() - t0)
    system = build("system", cfg.system, model=cfg.model, loss=cfg.loss, optim=cfg.optim,
                   visuals={"out_dir": str(run_dir / "val_images"), "max_scenes": 4},
                   fg_ray_fraction=float(cfg.get("fg_ray_fraction", 0.5)))
    n_params = system.net.num_parameters()
    log.info("model parameters: %s", n_params)
    trainer = build_trainer(cfg, str(run_dir))
    trainer.fit(system, datamodule=dm, ckpt_path=cfg.get("ckpt_path"))
    result = {"run_dir": str(run_dir), "parameters": n_params, "global_step": int(trainer.global_step)}
    if cfg.get("final_eval", True) and trainer.is_global_zero:
        ecfg = EvalConfig.from_any(cfg.get("eval"))
        methods = {"moremouse": MoReMouseMethod(net=system.net, label=f"MoReMouse ({cfg.get('experiment_name', 'run')})")}
        methods.update(build_methods({name: {"name": name} for name in cfg.get("eval_baselines") or []},
                                     scene_context(cfg.body, cfg.pose_prior, cfg.data.generation)))
        with torch.no_grad():
            results = evaluate_methods(methods, str(dm.root), ecfg, out_dir=run_dir / "eval")
        notes = {"experiment": cfg.get("experiment_name", "custom"), "global_step": int(trainer.global_step),
                 "loss_terms": ",".join(f"{k}={v}" for k, v in system.criterion.weights.items()),
                 "lpips_loss": system.criterion.lpips_status or "not in objective",
                 "data": str(dm.root)}
        paths = write_evaluation(results, run_dir / "eval", "moremouse", notes)
        log.info("evaluation: %s", {k: results["moremouse"].get(k) for k in ("psnr", "ssim", "lpips", "iou")})
        for name, r in results.items():
            print(f"[eval] {name}: " + " ".join(f"{k}={r.get(k)}" for k in ("psnr", "ssim", "lpips", "iou")))
        print(f"[eval] wrote {paths['summary']} and {paths['summary_md']}")
        result["eval"] = results
    print(f"run directory: {run_dir}")
    return result


#: console-script entry point (Hydra main over configs/train.yaml)
main = hydra_entry("train")(run)

if __name__ == "__main__":
    main()
