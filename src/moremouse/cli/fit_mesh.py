"""``moremouse-fit-mesh``: fit the body model's Ψ = {θ, B, r, t, s} to a mesh of its topology.

Examples::

    moremouse-fit-mesh mesh=.../mammal_fits_world_mm/mouse_frame0.obj out=/tmp/frame0_psi.npz
    moremouse-fit-mesh mesh=scene_mesh.ply out=psi.npz mm_per_unit=180 fit.iterations=[30,60,300]
    moremouse-fit-mesh mesh=[f0.obj,f1.obj,f2.obj] out=seq.npz 'warm_fit={iterations:[0,0,400]}'

Writes ``out`` (.npz: the PoseParams fields theta (T,J,3), bone_lengths (T,NB), rotation (T,3),
translation (T,3) mm, scale (T,1), T = number of meshes; read with
``PoseParams.from_numpy_dict(np.load(out))``) and a JSON report (``report``, default ``out`` with
``.json``; for a list of meshes ``{"frames": [one report per mesh]}``), both atomically. Both paths
are checked before the fit: writable, and not there yet unless ``overwrite=true`` (an existing
result is never silently replaced). A target far larger or smaller than the body (a wrong
``mm_per_unit``) and a poor fit are warned about on stderr.
"""

from __future__ import annotations

import json
import logging
import sys
from pathlib import Path

import numpy as np
from omegaconf import DictConfig, OmegaConf

from ..errors import ConfigError, RunDirError
from ..utils.config_checks import check_config
from ..utils.output_folders import writable_file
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
    """(out, report) paths, checked before any work: suffixes, not in the assets, writable, and not
    already there unless ``overwrite=true``."""
    for key in ("mesh", "out"):
        if OmegaConf.is_missing(cfg, key) or not cfg.get(key):
            raise ConfigError(f"{key}=... is required (moremouse-fit-mesh mesh=MESH.obj out=PSI.npz)")
    out = Path(str(cfg.out)).expanduser()
    if out.suffix != ".npz":
        raise ConfigError(f"out must be a .npz file, got {out}")
    report = Path(str(cfg.report)).expanduser() if cfg.get("report") else out.with_suffix(".json")
    if report.suffix != ".json":
        raise ConfigError(f"report must be a .json file, got {report}")
    _refuse_assets(out, report)
    overwrite = bool(cfg.get("overwrite", False))
    writable_file(out, "out", overwrite)
    writable_file(report, "report", overwrite)
    return out, report


#: a target whose extent (in mm, after mm_per_unit) is this many times larger or smaller than the
#: body's rest mesh is almost surely in other units: warned about (the fit still runs)
SCALE_WARN_RATIO = 5.0
#: mean residual (fraction of the body's extent) above which the fit is reported as poor
RESIDUAL_WARN_FRACTION = 0.05


def _warn(msg: str) -> None:
    log.warning(msg)
    print(f"warning: {msg}", file=sys.stderr)


def _extent(v) -> float:
    v = np.asarray(v, np.float64)
    return float((v.max(0) - v.min(0)).max()) if len(v) else 0.0


def _check_scale(body, paths, meshes, mm_per_unit: float) -> float:
    """Warn (stderr + log) about a target far larger or smaller than the body (a wrong
    ``mm_per_unit`` or coordinates of another unit); returns the body's extent in mm."""
    body_mm = _extent(body.rest_vertices.detach().cpu().numpy())
    for path, (v, _) in zip(paths, meshes):
        mm = _extent(v) * mm_per_unit
        if body_mm > 0 and not (body_mm / SCALE_WARN_RATIO <= mm <= body_mm * SCALE_WARN_RATIO):
            _warn(f"{path} spans {mm:.3g} mm at mm_per_unit={mm_per_unit:g}, the body about {body_mm:.0f} mm: "
                  "check mm_per_unit (1 for DANNCE world mm, 180 for dense-view scene units)")
    return body_mm


def run(cfg: DictConfig) -> dict:
    """Read ``mesh``, fit Ψ of ``body`` to it, write ``out`` + the report; returns the report."""
    from ..body.fit_mesh import MeshFitOptions, fit_body_to_meshes
    from ..embedding.mesh import load_mesh_file
    from ..registry import build_from_cfg
    from ..utils.config import plain_dict
    from ..utils.paths import atomic_path

    check_config(cfg, ["fit_mesh"])
    out, report_path = _outputs(cfg)
    overwrite = bool(cfg.get("overwrite", False))
    MeshFitOptions.from_dict(plain_dict(cfg.get("fit")))  # the fit options, before any mesh is read
    if cfg.get("warm_fit") is not None:
        MeshFitOptions.from_dict(plain_dict(cfg.warm_fit))

    is_list = OmegaConf.is_list(cfg.mesh)
    paths = [str(m) for m in cfg.mesh] if is_list else [str(cfg.mesh)]
    meshes = [load_mesh_file(m) for m in paths]
    body = build_from_cfg("body", cfg.body)
    body_mm = _check_scale(body, paths, meshes, float(cfg.mm_per_unit))
    warm = plain_dict(cfg.warm_fit) if cfg.get("warm_fit") is not None else None
    params, reports = fit_body_to_meshes(body, [v for v, _ in meshes], mm_per_unit=float(cfg.mm_per_unit),
                                         warm_start=bool(cfg.warm_start), options=plain_dict(cfg.get("fit")),
                                         warm_options=warm, names=paths, faces_list=[f for _, f in meshes])
    for path, rep in zip(paths, reports):
        rep["mesh"] = path
    head = {"body": plain_dict(cfg.body), "out": str(out)}
    report = {**head, "frames": reports} if is_list else {**head, **reports[0]}
    for path in (out, report_path):
        path.parent.mkdir(parents=True, exist_ok=True)
    try:  # never replace a file that appeared during the fit (another run) unless overwrite=true
        with atomic_path(out, replace=overwrite) as tmp, open(tmp, "wb") as fh:
            np.savez(fh, **params.to_numpy_dict())
        with atomic_path(report_path, replace=overwrite) as tmp:
            Path(tmp).write_text(json.dumps(report, indent=1))
    except FileExistsError as exc:
        raise RunDirError(f"{exc.filename2 or exc.filename or out} appeared while fitting (another run?); it was "
                          "not replaced: choose another out=, or pass overwrite=true") from None
    res = []
    for path, rep in zip(paths, reports):
        r = rep["residual_mm"]
        if body_mm > 0 and not r["mean"] <= RESIDUAL_WARN_FRACTION * body_mm:
            _warn(f"{path}: mean residual {r['mean']:.3g} mm is more than {RESIDUAL_WARN_FRACTION:.0%} of the body's "
                  f"{body_mm:.0f} mm: a poor fit (check mm_per_unit and that the mesh is the body's topology)")
        log.info("%s: residual mean %.4f / median %.4f / max %.4f mm in %.1f s", path, r["mean"], r["median"],
                 r["max"], rep["seconds"])
        res.append({k: round(v, 4) for k, v in r.items()})
    print(json.dumps({"out": str(out), "report": str(report_path), "meshes": len(paths),
                      "vertices": reports[0]["vertices"], "residual_mm": res if is_list else res[0],
                      "iterations": sum(r["iterations"] for r in reports),
                      "seconds": round(sum(r["seconds"] for r in reports), 3)}))
    return report


main = hydra_entry("fit_mesh")(run)

if __name__ == "__main__":
    main()
