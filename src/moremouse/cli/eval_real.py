"""``moremouse-eval-real``: a trained checkpoint on the six real views of markerless_mouse_1 frame 0.

    moremouse-eval-real ckpt_path=RUN/checkpoints/last.ckpt             # out = the Hydra run dir
    moremouse-eval-real ckpt_path=... real.render_scale=0.5 real.canonical=heading out=DIR

Needs the real assets (``../shared/assets`` or ``$MOREMOUSE_ASSETS``). Writes real_frame.json,
real_frame.md and real_frame.png into ``out`` (see :mod:`moremouse.evaluation.real_frame`). ``ckpt=`` is a
deprecated alias of ``ckpt_path=``.
"""

from __future__ import annotations

from pathlib import Path

from omegaconf import DictConfig

from ._hydra import hydra_entry, resolve_ckpt


def run(cfg: DictConfig) -> dict:
    from ..evaluation.real_frame import RealFrameConfig, run_real_frame

    out = Path(cfg.get("out") or cfg.paths.output_dir)
    res = run_real_frame(resolve_ckpt(cfg), out, RealFrameConfig.from_any(cfg.real), assets_root=cfg.get("assets_dir"))
    print(Path(res["outputs"]["md"]).read_text())
    print(f"wrote {', '.join(res['outputs'].values())}")
    return res


#: console-script entry point (Hydra main over configs/eval_real.yaml)
main = hydra_entry("eval_real")(run)

if __name__ == "__main__":
    main()
