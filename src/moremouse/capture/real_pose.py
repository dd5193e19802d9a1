"""Ψ for the real markerless_mouse_1 frame 0: MAMMAL's Ψ fitted to the frame's MAMMAL fit mesh, cached.

The real assets hold the fitted *mesh* (``mammal_fits_world_mm/mouse_frame0.obj``, DANNCE world mm), not
Ψ; :func:`frame0_pose` runs :func:`moremouse.body.fit_mesh.fit_body_to_mesh` once (1-3 min on this CPU)
and caches Ψ + the fit report in the user cache (never beside the assets), keyed by the body config,
the fit options and the OBJ's size and mtime. :func:`import_frame0_with_pose` writes the frame-0
capture with that Ψ in ``params/000000.npz`` (what avatar training needs).

    python -m moremouse.capture.real_pose OUT_DIR [--size 160x142]
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import sys
from pathlib import Path
from typing import Any, Dict, Optional, Tuple

import numpy as np

from ..body.base import PoseParams
from ..errors import InputError, MoReMouseError
from ..utils.output_folders import canonical
from ..utils.paths import atomic_path, cache_dir
from .real import frame0_dir, import_frame0_real, load_frame0_fit

#: the body the Ψ drives (configs/body/mammal.yaml defaults: mouth interior dropped, 13060 vertices)
DEFAULT_BODY = {"name": "mammal", "drop_mouth_interior": True}


def _cache_key(body: Dict[str, Any], options: Optional[Dict[str, Any]], obj: Path) -> str:
    st = obj.stat()
    geometry = {k: v for k, v in body.items() if k not in ("texture_path", "texture_rows")}  # texture: no effect on Ψ
    key = canonical({"body": geometry, "options": options or {}, "obj": [obj.name, st.st_size, int(st.st_mtime)]})
    return hashlib.sha1(key.encode()).hexdigest()[:12]


def frame0_pose(assets_root: Optional[os.PathLike] = None, body: Optional[Dict[str, Any]] = None,
                options: Optional[Dict[str, Any]] = None, cache: Optional[os.PathLike] = None
                ) -> Tuple[PoseParams, Dict[str, Any]]:
    """(PoseParams of batch 1, fit report) of frame 0's MAMMAL fit; cached in ``cache`` (default the
    user cache ``fits/``) as ``frame0_mammal-<key>.npz`` + ``.json``."""
    from ..body.fit_mesh import fit_body_to_mesh
    from ..registry import build_from_cfg

    body = dict(body or DEFAULT_BODY)
    obj = frame0_dir(assets_root) / "mammal_fits_world_mm" / "mouse_frame0.obj"
    folder = Path(cache) if cache is not None else cache_dir("fits")
    stem = folder / f"frame0_mammal-{_cache_key(body, options, obj)}"
    npz, rep = stem.with_suffix(".npz"), stem.with_suffix(".json")
    if npz.is_file() and rep.is_file():
        with np.load(npz, allow_pickle=False) as d:
            return PoseParams.from_numpy_dict(d), json.loads(rep.read_text())
    folder.mkdir(parents=True, exist_ok=True)
    mesh = load_frame0_fit(assets_root)
    model = build_from_cfg("body", body)
    params, report = fit_body_to_mesh(model, mesh["vertices"].astype(np.float64), mesh["faces"], options=options,
                                      what=str(obj))
    with atomic_path(npz, ".npz") as tmp:
        np.savez(tmp, **params.to_numpy_dict())
    with atomic_path(rep) as tmp:
        tmp.write_text(json.dumps({"body": body, "obj": str(obj), **report}, indent=2))
    return params, report


def import_frame0_with_pose(out: os.PathLike, assets_root: Optional[os.PathLike] = None,
                            size: Optional[Tuple[int, int]] = None, body: Optional[Dict[str, Any]] = None,
                            options: Optional[Dict[str, Any]] = None, cache: Optional[os.PathLike] = None
                            ) -> Tuple[Path, Dict[str, Any]]:
    """The frame-0 capture (:func:`import_frame0_real`) with the fitted Ψ in its params; returns
    (capture folder, fit report). ``cache``: where the fit is cached (default: the user cache)."""
    params, report = frame0_pose(assets_root, body, options, cache)
    root = import_frame0_real(out, assets_root, size=size, pose=params.to_numpy_dict())
    return root, report


def parse_size(text: Optional[str]) -> Optional[Tuple[int, int]]:
    """``"WxH"`` -> (W, H); None stays None."""
    if text in (None, "", "null"):
        return None
    try:
        w, h = (int(x) for x in str(text).lower().split("x"))
    except ValueError:
        raise InputError(f"size must be WIDTHxHEIGHT (e.g. 160x142), got {text!r}") from None
    if w < 8 or h < 8:
        raise InputError(f"size must be at least 8x8, got {text!r}")
    return w, h


def main(argv=None) -> None:
    p = argparse.ArgumentParser(prog="python -m moremouse.capture.real_pose", description=__doc__.split("\n\n")[0])
    p.add_argument("out", help="capture folder to create (never beside the assets)")
    p.add_argument("--assets", default=None, help="folder holding real/ (default: shared/assets lookup)")
    p.add_argument("--size", default=None, help="WIDTHxHEIGHT of the stored tiles (default 640x569)")
    a = p.parse_args(argv)
    try:
        root, report = import_frame0_with_pose(a.out, a.assets, parse_size(a.size))
    except (FileNotFoundError, ValueError, MoReMouseError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        sys.exit(2)
    print(f"{root} (fit residual {report['residual_mm']['mean']:.3f} mm mean)")


if __name__ == "__main__":
    main()
