"""``moremouse-reconstruct``: one photo, a folder of photos or a video of a mouse -> meshes, views.

    moremouse-reconstruct ckpt_path=RUN/checkpoints/last.ckpt input=photo.png            # out = the Hydra run dir
    moremouse-reconstruct ckpt_path=... input=frames/ mask=masks/ out=recon/ device=cuda
    moremouse-reconstruct ckpt_path=... input=video.mp4 mask=mog2 turntable=true out=recon/

``ckpt=`` is a deprecated alias of ``ckpt_path=``. Outputs per frame under ``out/<frame>/``, the
run's ``frames.json`` and ``run.json`` (docs/reconstruct.md). Exit status: 0 when some frame is
reconstructed or already complete, 1 when every frame failed, 2 for a user error.
"""

from __future__ import annotations

import logging
import sys
from pathlib import Path

from omegaconf import DictConfig

from ._hydra import hydra_entry, resolve_ckpt

log = logging.getLogger("moremouse")


def run(cfg: DictConfig) -> dict:
    from ..reconstruct.config import ReconstructConfig
    from ..reconstruct.runner import report, run_reconstruction

    rc = ReconstructConfig.from_any({k: v for k, v in cfg.items() if k not in ("hydra", "paths", "ckpt")})
    rc.ckpt_path = resolve_ckpt(cfg, required=False)
    if rc.ckpt_path is None:  # the weights the project trained and ships (moremouse.weights)
        from ..weights import DEFAULT, released_checkpoint

        rc.ckpt_path = str(released_checkpoint())
        log.info("no ckpt_path given: using the released weights %r (%s)", DEFAULT, rc.ckpt_path)
    rc.out = str(cfg.get("out") or Path(cfg.paths.output_dir) / "reconstruct")
    summary = run_reconstruction(rc)
    print(report(summary))
    if summary["exit_code"]:
        print("error: every frame failed (reasons above)", file=sys.stderr)
        sys.exit(summary["exit_code"])
    return summary


#: console-script entry point (Hydra main over configs/reconstruct.yaml)
main = hydra_entry("reconstruct")(run)

if __name__ == "__main__":
    main()
