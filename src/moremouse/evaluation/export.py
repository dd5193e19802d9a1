"""Export the evaluation inputs and cameras, so that a method run elsewhere can be scored here.

For every evaluation scene (the scenes, input views and preprocessing :func:`evaluate_methods`
uses: :func:`.runner.eval_dataset`) ``export_eval`` writes::

    OUT/manifest.json                 layout, layout_version, dataset_id, eval settings, scenes
    OUT/scene_SSSS/input.png          preprocessed input RGB (8-bit), as methods get it
    OUT/scene_SSSS/input_mask.png     its mask (8-bit grey)
    OUT/scene_SSSS/input_rgba.png     RGB with the mask as alpha (for methods that want RGBA)
    OUT/scene_SSSS/input.npz          float32 rgb (H,W,3) and mask (H,W,1), exactly as fed
    OUT/scene_SSSS/cameras.json       the input camera and every target camera (see below)

``SSSS`` is the dataset's scene index. Cameras are in the dense-view scene frame (mouse at the
origin, millimetres / 180, z up) and the OpenCV convention ``x_pix ~ K (R X + t)``; each record
also has ``w2c`` / ``c2w`` (4x4, OpenCV axes), ``c2w_opengl`` (x right, y up, z backward) and, for
targets, ``pose_in_input_frame`` = ``w2c_input @ c2w_target`` (the target's camera-to-world
matrix when the world is the input camera's frame, the LRM convention). The input's ``K`` is the
preprocessed intrinsics ``A @ K_original`` (``transform`` = A). The renders an external method
must write back are described in ``docs/methods.md`` (:mod:`moremouse.baselines.external` reads them).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Dict, List, Optional

import numpy as np
import torch
from torch import Tensor

from ..cameras import Cameras
from ..utils.images import save_png
from ..utils.paths import atomic_path
from ..errors import InputError
from .runner import EvalConfig, _real_input, eval_dataset, target_cameras

LAYOUT = "moremouse-eval-export"
LAYOUT_VERSION = 1
FRAME = "dense-view scene frame: mouse at the origin, millimetres / 180, z up, head towards -y"
CONVENTION = "opencv: x_pix = K * distort(R X + t); camera x right, y down, z forward"
#: eval settings that change what methods are given (recorded in the manifest)
EVAL_KEYS = ("seed", "input_fraction", "input_size", "resolution", "max_scenes")


def dataset_id(generation: Any, body: Any, pose_prior: Any) -> str:
    """The dense-view dataset's id: the hash its folder is named by (``dense_view-<id>``)."""
    from ..data.plan import config_hash
    from ..utils.config import plain_dict

    return config_hash(plain_dict(generation), plain_dict(body), plain_dict(pose_prior))


def scene_dir(scene: int) -> str:
    """Folder name of a dataset scene in the export and in a renders folder."""
    return f"scene_{int(scene):04d}"


def render_files(view: int) -> Dict[str, str]:
    """File names (inside the scene folder) an external method writes for target view ``view``."""
    return {"rgb": f"view_{int(view):02d}.png", "mask": f"view_{int(view):02d}_mask.png",
            "embedding": f"view_{int(view):02d}_embedding.png"}


def _mat4(R: Tensor, t: Tensor) -> Tensor:
    """World-to-camera 4x4 from R (3,3), t (3,)."""
    m = torch.eye(4, dtype=torch.float64)
    m[:3, :3], m[:3, 3] = R.double(), t.double()
    return m


def camera_record(cams: Cameras, i: int, view: int, name: str, input_w2c: Optional[Tensor] = None) -> Dict[str, Any]:
    """Camera ``i`` of ``cams`` (scene view ``view``) as JSON: K, R, t, dist, size and pose matrices."""
    w2c = _mat4(cams.R[i], cams.t[i])
    c2w = torch.linalg.inv(w2c)
    rec = {"view": int(view), "name": name, "width": cams.width, "height": cams.height,
           "K": cams.K[i].tolist(), "R": cams.R[i].tolist(), "t": cams.t[i].tolist(), "dist": cams.dist[i].tolist(),
           "w2c": w2c.tolist(), "c2w": c2w.tolist(),
           "c2w_opengl": (c2w @ torch.diag(torch.tensor([1.0, -1.0, -1.0, 1.0], dtype=torch.float64))).tolist(),
           "distance_to_origin": float(c2w[:3, 3].norm()),
           "fov_y_deg": float(2 * torch.atan(cams.height / (2 * cams.K[i, 1, 1].double())) * 180 / np.pi)}
    if input_w2c is not None:
        rec["pose_in_input_frame"] = (input_w2c @ c2w).tolist()
    return rec


def _write_inputs(folder: Path, rgb: Tensor, mask: Tensor) -> None:
    """input.png, input_mask.png, input_rgba.png and the exact float input.npz."""
    save_png(folder / "input.png", rgb)
    save_png(folder / "input_mask.png", mask, keep_gray=True)
    rgba = np.concatenate([_u8(rgb), _u8(mask)], -1)
    from PIL import Image

    with atomic_path(folder / "input_rgba.png") as tmp:
        Image.fromarray(rgba, "RGBA").save(tmp, format="PNG")
    with atomic_path(folder / "input.npz") as tmp:
        with open(tmp, "wb") as f:
            np.savez(f, rgb=rgb.float().numpy(), mask=mask.float().numpy())


def _u8(x: Tensor) -> np.ndarray:
    return (np.clip(x.float().numpy(), 0, 1) * 255 + 0.5).astype(np.uint8)


def export_scene(ds: Any, index: int, cfg: EvalConfig, out: Path) -> Dict[str, Any]:
    """Write scene ``index`` of the evaluated split; returns its manifest record."""
    sample = ds[index]
    scene = int(sample["scene"])
    names = [c.get("name", f"cam{j}") for j, c in enumerate(ds.reader.meta(scene)["cameras"]["cameras"])]
    inp = _real_input(sample)
    cams = target_cameras(sample, cfg)
    views = [int(v) for v in sample["target_views"]]
    in_view = int(sample["input_view"])
    folder = out / scene_dir(scene)
    _write_inputs(folder, inp.rgb, inp.mask)
    input_rec = camera_record(inp.camera, 0, in_view, names[in_view])
    input_rec.update(K_original=sample["input_K"].tolist(), transform=sample["input_transform"].tolist())
    w2c_in = torch.tensor(input_rec["w2c"], dtype=torch.float64)
    targets = [camera_record(cams, j, v, names[v], w2c_in) for j, v in enumerate(views)]
    doc = {"frame": FRAME, "convention": CONVENTION, "scene": scene, "input": input_rec, "targets": targets}
    with atomic_path(folder / "cameras.json") as tmp:
        tmp.write_text(json.dumps(doc, indent=1))
    short = ("view", "K", "R", "t")
    return {"dir": scene_dir(scene), "scene": scene, "frame": int(sample["frame"]), "input_view": in_view,
            "target_views": views, "target_size": [cams.height, cams.width], "input_camera": {k: input_rec[k] for k in (*short, "width", "height")},
            "target_cameras": [{k: r[k] for k in short} for r in targets]}


def export_eval(data_root: str, out: Path, cfg: EvalConfig, progress: bool = True) -> Dict[str, Any]:
    """Write the evaluation inputs and cameras of ``data_root`` (see the module doc) into ``out``;
    returns the manifest (written last, so a folder without one is an unfinished export)."""
    from tqdm import tqdm

    from .. import __version__
    from ..data.shards import read_manifest

    out = Path(out)
    ds, n = eval_dataset(data_root, cfg)
    manifest = read_manifest(Path(data_root))
    scenes: List[Dict[str, Any]] = [export_scene(ds, i, cfg, out)
                                    for i in tqdm(range(n), desc="export", disable=not progress)]
    first = scenes[0]
    if any(s["target_size"] != first["target_size"] for s in scenes):
        raise InputError(f"{data_root}: evaluation scenes have different view sizes; export them with eval.resolution=N")
    doc = {"layout": LAYOUT, "layout_version": LAYOUT_VERSION,
           "dataset_id": dataset_id(manifest["generation"], manifest["body"], manifest["pose_prior"]),
           "data_root": str(data_root), "background": ds.background,
           "eval": {k: getattr(cfg, k) for k in EVAL_KEYS}, "num_scenes": n,
           "target_size": first["target_size"],
           "input_size": [first["input_camera"]["height"], first["input_camera"]["width"]],
           "frame": FRAME, "convention": CONVENTION,
           "renders": {"rgb": "<dir>/view_VV.png", "mask": "<dir>/view_VV_mask.png (optional)",
                       "embedding": "<dir>/view_VV_embedding.png (optional)", "VV": "target view, 2 digits"},
           "created_by": f"moremouse-export-eval (moremouse {__version__})", "scenes": scenes}
    with atomic_path(out / "manifest.json") as tmp:
        tmp.write_text(json.dumps(doc, indent=1))
    return doc


__all__ = ["LAYOUT", "LAYOUT_VERSION", "camera_record", "dataset_id", "export_eval", "export_scene", "render_files",
           "scene_dir"]
