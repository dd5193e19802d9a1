"""``moremouse-fit-mesh``: fit the body model's Ψ = {θ, B, r, t, s} to a mesh of its topology.

Examples::

    moremouse-fit-mesh mesh=.../mammal_fits_world_mm/mouse_frame0.obj out=/tmp/frame0_psi.npz
    moremouse-fit-mesh mesh=scene_mesh.ply out=psi.npz mm_per_unit=180 fit.iterations=[30,60,300]

Writes ``out`` (.npz: the PoseParams fields theta (1,J,3), bone_lengths (1,NB), rotation (1,3),
translation (1,3) mm, scale (1,1); read with ``PoseParams.from_numpy_dict(np.load(out))``) and a JSON
report (``report``, default ``out`` with ``.json``), both atomically.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path

import numpy as np
from omegaconf import DictConfig, OmegaConf

from ..errors import ConfigError, RunDirError
from ._hydra import hydra_entry

log = logging.getLogger("moremouse.fit_mesh")


def _refuse_assets(*paths: Path) -> None:
    from ..utils.paths import assets_dir

    root = assets_dir()
    if root is None:
        return
    root = root.resolve()
    for p in paths:
        r = p.resolve()
        if r == root or root in r.parents:
            raise RunDirError(f"refusing to write {p} inside the asset folder {root}")


def _outputs(cfg: DictConfig):
    for key in ("mesh", "out"):
        if OmegaConf.is_missing(cfg, key) or not cfg.get(key):
            raise ConfigError(f"{key}=... is required (moremouse-fit-mesh mesh=MESH.obj out=PSI.npz)")
    out = Path(str(cfg.out))
    if out.suffix != ".npz":
        raise ConfigError(f"out must be a .npz file, got {out}")
    report = Path(str(cfg.report)) if cfg.get("report") else out.with_suffix(".json")
    if report.suffix != ".json":
        raise ConfigError(f"report must be a .json file, got {report}")
    _refuse_assets(out, report)
    return out, report


def run(cfg: DictConfig) -> dict:
    """Read ``mesh``, fit Ψ of ``body`` to it, write ``out`` + the report; returns the report."""
    out, report_path = _outputs(cfg)
    from ..body.fit_mesh import fit_body_to_mesh
    from ..embedding.mesh import load_mesh_file
    from ..registry import build_from_cfg
    from ..utils.config import plain_dict
    from ..utils.paths import atomic_path

    vertices, faces = load_mesh_file(str(cfg.mesh))
    body = build_from_cfg("body", cfg.body)
    params, report = fit_body_to_mesh(body, vertices, faces, mm_per_unit=float(cfg.mm_per_unit),
                                      options=plain_dict(cfg.get("fit")), what=str(cfg.mesh))
    report = {"mesh": str(cfg.mesh), "body": plain_dict(cfg.body), "out": str(out), **report}
    for path in (out, report_path):
        path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(out) as tmp, open(tmp, "wb") as fh:
        np.savez(fh, **params.to_numpy_dict())
    with atomic_path(report_path) as tmp:
        Path(tmp).write_text(json.dumps(report, indent=1))
    res = report["residual_mm"]
    log.info("residual mean %.4f / median %.4f / max %.4f mm in %.1f s", res["mean"], res["median"], res["max"],
             report["seconds"])
    print(json.dumps({"out": str(out), "report": str(report_path), "vertices": report["vertices"],
                      "residual_mm": {k: round(v, 4) for k, v in res.items()}, "iterations": report["iterations"],
                      "seconds": report["seconds"]}))
    return report


main = hydra_entry("fit_mesh")(run)

if __name__ == "__main__":
    main()
