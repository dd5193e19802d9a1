"""``moremouse-train``: train MoReMouse (Lightning), then evaluate on the held-out frames.

    moremouse-train experiment=full             # embedded default: procedural mouse, tiny model, CPU
    moremouse-train experiment=no_embedding     # the paper's ablation
    moremouse-train experiment=paper_full       # paper shapes / data / schedule on GPUs (DDP)
    moremouse-train ckpt_path=RUN/checkpoints/last.ckpt          # resume stage 1 (then run stage 2)
    moremouse-train ckpt_path=RUN/stage2/checkpoints/last.ckpt   # resume stage 2

Two stages (paper: NeRF, then DMTet; ``stage2=none`` trains the NeRF stage only). Writes into the
run directory: checkpoints/ (stage 1: every N steps + last.ckpt), csv/version_0/metrics.csv,
val_images/*.png (input | predicted novel views | ground truth, RGB and embedding); the same for
stage 2 under stage2/ (+ stage2/init_overlap.json: silhouette IoU of the first DMTet render against
the stage-1 NeRF render); and eval/summary.json + eval/summary.md (+ results.csv/.png,
qualitative.png, per_view.csv) with both stages side by side (``moremouse`` = the final stage,
``moremouse_nerf`` = stage 1); every model is also scored with blank and shuffled inputs and
flagged input-blind when it does not beat them.
"""

from __future__ import annotations

import logging
import time

from omegaconf import DictConfig

from ._hydra import hydra_entry
from .run_guard import open_run, resolve_run_dir  # noqa: F401  (resolve_run_dir: re-exported)

log = logging.getLogger("moremouse.train")


def run(cfg: DictConfig) -> dict:
    import lightning as L

    from ..registry import build_from_cfg
    from ..systems.stages import checkpoint_stage, stage2_enabled

    # config types / sizes, run-folder lock, resume check, then config.yaml or config-resume-N.yaml (run_guard.py)
    guard = open_run(cfg)
    run_dir = guard.run_dir
    if cfg.get("system") == "agam":  # the Gaussian avatar: trained on a capture, one stage (moremouse.avatar.train)
        from ..avatar.train import run_agam

        return run_agam(cfg, run_dir)
    L.seed_everything(int(cfg.seed), workers=True)
    dm = build_from_cfg("dataset", {"name": cfg.data.name}, data=cfg.data, body=cfg.body, pose_prior=cfg.pose_prior,
                        data_dir=str(cfg.paths.data_dir))
    t0 = time.perf_counter()
    dm.prepare_data()
    log.info("dense-view dataset ready at %s (%.1f s)", dm.root, time.perf_counter() - t0)
    resume_stage = checkpoint_stage(cfg.get("ckpt_path"))
    _check_stage_resume(cfg, run_dir, resume_stage)
    timings = {}
    t0 = time.perf_counter()
    system1, trainer = _stage1(cfg, dm, run_dir, skip=resume_stage == 2)
    timings["stage1_s"] = round(time.perf_counter() - t0, 1)
    systems = {"nerf": system1}
    if stage2_enabled(cfg):
        t0 = time.perf_counter()
        systems["dmtet"], trainer = _stage2(cfg, dm, run_dir, system1, resume=resume_stage == 2)
        timings["stage2_s"] = round(time.perf_counter() - t0, 1)
    final = systems.get("dmtet", system1)
    n_params = final.net.num_parameters()
    result = {"run_dir": str(run_dir), "parameters": n_params, "global_step": int(trainer.global_step),
              "stages": list(systems), **timings}
    print("[train] " + " ".join(f"{k}={v}" for k, v in timings.items()))
    if cfg.get("final_eval", True) and trainer.is_global_zero:
        t0 = time.perf_counter()
        result["eval"] = _final_eval(cfg, dm, run_dir, systems, int(trainer.global_step))
        result["eval_s"] = round(time.perf_counter() - t0, 1)
    print(f"run directory: {run_dir}")
    return result


def _check_stage_resume(cfg: DictConfig, run_dir, resume_stage: int) -> None:
    """Refuse, before any training, to continue stage 1 of a run whose stage 2 has started (its
    stage-2 checkpoints would no longer follow from the stage-1 weights)."""
    from ..errors import RunDirError
    from ..systems.stages import STAGE2_DIR, stage2_enabled

    ckpts = run_dir / STAGE2_DIR / "checkpoints"
    if resume_stage == 1 and stage2_enabled(cfg) and any(ckpts.glob("*.ckpt")):
        raise RunDirError(f"{run_dir}: stage 2 (DMTet) of this run has started: resume it with "
                          f"ckpt_path={ckpts / 'last.ckpt'}, or continue stage 1 alone with stage2=none")


def _build_system(cfg: DictConfig, out_dir):
    from ..registry import build

    return build("system", cfg.system, model=cfg.model, loss=cfg.loss, optim=cfg.optim,
                 visuals={"out_dir": str(out_dir / "val_images"), "max_scenes": 4},
                 fg_ray_fraction=float(cfg.get("fg_ray_fraction", 0.5)))


def _stage1(cfg: DictConfig, dm, run_dir, skip: bool):
    """Stage 1 (NeRF): train (or resume) into RUN; ``skip`` (a stage-2 resume) only loads its
    final weights from RUN/checkpoints/last.ckpt for the evaluation."""
    from ..systems.factory import build_trainer

    system = _build_system(cfg, run_dir)
    log.info("model parameters: %s", system.net.num_parameters())
    trainer = build_trainer(cfg, str(run_dir))
    if skip:
        from ..baselines.moremouse_method import load_network

        last = run_dir / "checkpoints" / "last.ckpt"
        system.net.load_state_dict(load_network(str(last)).state_dict())
        log.info("stage 1 (NeRF) already trained: weights from %s", last)
    else:
        trainer.fit(system, datamodule=dm, ckpt_path=cfg.get("ckpt_path"))
    return system, trainer


def _stage2(cfg: DictConfig, dm, run_dir, system1, resume: bool):
    """Stage 2 (DMTet) into RUN/stage2, initialised from the stage-1 network (or resumed)."""
    import json

    from ..systems.factory import build_trainer
    from ..systems.stages import STAGE2_DIR, init_stage2, initial_overlap, stage2_config
    from ..utils.paths import atomic_path

    cfg2 = stage2_config(cfg)
    out_dir = run_dir / STAGE2_DIR
    system2 = _build_system(cfg2, out_dir)
    if not resume:
        init_stage2(system2.net, system1.net)
        dm.setup("fit")
        overlap = initial_overlap(system1.net, system2.net, dm.val_dataloader(), int(system2.render_resolution or 64))
        out_dir.mkdir(parents=True, exist_ok=True)
        with atomic_path(out_dir / "init_overlap.json") as tmp:
            tmp.write_text(json.dumps(overlap, indent=2))
        print("[stage2] first DMTet render vs stage-1 NeRF render: " + " ".join(f"{k}={v}" for k, v in overlap.items()))
    trainer = build_trainer(cfg2, str(out_dir))
    trainer.fit(system2, datamodule=dm, ckpt_path=cfg.get("ckpt_path") if resume else None)
    return system2, trainer


def _final_eval(cfg: DictConfig, dm, run_dir, systems: dict, global_step: int) -> dict:
    """Both stages (when trained) and the baselines on the held-out frames, into RUN/eval."""
    import torch

    from ..baselines import MoReMouseMethod, build_methods, scene_context
    from ..evaluation import EvalConfig, evaluate_methods, write_evaluation

    ecfg = EvalConfig.from_any(cfg.get("eval"))
    name = cfg.get("experiment_name", "run")
    final = systems.get("dmtet", systems["nerf"])
    stage = ", DMTet" if "dmtet" in systems else ""
    view = str(cfg.get("eval_viewpoint") or "estimate")
    pose = {"viewpoint": view, "pose_estimator": cfg.get("pose_estimator")} if view == "estimate" else {}
    methods = {"moremouse": MoReMouseMethod(net=final.net, label=f"MoReMouse ({name}{stage}"
                                            f"{', estimated viewpoint' if pose else ''})", **pose)}
    if pose:
        methods["moremouse_given_camera"] = MoReMouseMethod(
            net=final.net, label=f"MoReMouse ({name}{stage}, ORACLE: true input camera)")
    if "dmtet" in systems:
        methods["moremouse_nerf"] = MoReMouseMethod(net=systems["nerf"].net, label=f"MoReMouse ({name}, stage-1 NeRF)",
                                                    **pose)
    methods.update(build_methods({b: {"name": b} for b in cfg.get("eval_baselines") or []},
                                 scene_context(cfg.body, cfg.pose_prior, cfg.data.generation, dm.root)))
    with torch.no_grad():
        results = evaluate_methods(methods, str(dm.root), ecfg, out_dir=run_dir / "eval")
    notes = {"experiment": cfg.get("experiment_name", "custom"), "global_step": global_step,
             "stages": "+".join(systems),
             "loss_terms": ",".join(f"{k}={v}" for k, v in final.criterion.weights.items()),
             "lpips_loss": final.criterion.lpips_status or "not in objective",
             "data": str(dm.root)}
    paths = write_evaluation(results, run_dir / "eval", "moremouse", notes)
    for key, r in results.items():
        print(f"[eval] {key}: " + " ".join(f"{k}={r.get(k)}" for k in ("psnr", "ssim", "lpips", "iou")))
    print(f"[eval] wrote {paths['summary']} and {paths['summary_md']}")
    return results


#: console-script entry point (Hydra main over configs/train.yaml)
main = hydra_entry("train", snapshot=False)(run)  # .hydra/ is written by open_run, after its checks

if __name__ == "__main__":
    main()
