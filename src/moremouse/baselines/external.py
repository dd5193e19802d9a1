"""A method run elsewhere, scored from a folder of its renders (``external_renders``).

``moremouse-export-eval`` writes the evaluation inputs and cameras (:mod:`moremouse.evaluation.export`);
any upstream method renders them with its own scripts into a folder ROOT laid out as::

    ROOT/manifest.json                    a copy of the export's manifest.json (or ROOT = the export folder)
    ROOT/scene_SSSS/view_VV.png           RGB (or RGBA) render of target view VV of scene SSSS
    ROOT/scene_SSSS/view_VV_mask.png      optional silhouette (grey, 0..1)
    ROOT/scene_SSSS/view_VV_embedding.png optional embedding render (all views or none)

and ``moremouse-eval methods.ext='{name: external_renders, root: ROOT}'`` scores them. The mask is
the mask file when present, else the PNG's alpha, else the pixels whose colour differs from the
dataset's background by more than ``mask_threshold`` in some channel. RGBA renders are
composited over the background. The folder must belong to the evaluated dataset (manifest
``dataset_id``) and every exported scene and view must be there; each ``predict`` call's cameras
must be the exported ones. A render of another size than its camera is refused unless
``resize: true`` (then it is resampled with antialiasing).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Dict, List, Optional, Sequence

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor

from ..cameras import Cameras
from ..errors import ConfigError, InputError, InputNotFoundError
from ..registry import register
from .base import ReconstructionMethod

#: camera agreement between the export and the evaluation (relative to the entries' scale)
CAMERA_TOL = 1e-4


def read_export_manifest(root: Path) -> Dict[str, Any]:
    """``root/manifest.json`` of an export (layout and version checked; one-line errors)."""
    from ..evaluation.export import LAYOUT, LAYOUT_VERSION
    from ..utils.files import read_json

    path = Path(root) / "manifest.json"
    if not path.is_file():
        raise InputNotFoundError(f"{root}: no manifest.json; copy the moremouse-export-eval folder's manifest.json "
                                 "next to the renders (layout: docs/methods.md)")
    doc = read_json(path, "export manifest")
    if not isinstance(doc, dict) or doc.get("layout") != LAYOUT:
        raise InputError(f"{path}: not a moremouse-export-eval manifest (layout {LAYOUT!r} expected)")
    if doc.get("layout_version") != LAYOUT_VERSION:
        raise InputError(f"{path}: export layout version {doc.get('layout_version')!r}, this moremouse reads "
                         f"version {LAYOUT_VERSION}; export again with this version's moremouse-export-eval")
    return doc


def _missing(root: Path, scenes: Sequence[Dict[str, Any]], kind: str) -> List[str]:
    from ..evaluation.export import render_files

    return [f"{s['dir']}/{render_files(v)[kind]}" for s in scenes for v in s["target_views"]
            if not (root / s["dir"] / render_files(v)[kind]).is_file()]


def _close(a: Any, b: Any) -> bool:
    a, b = torch.as_tensor(a, dtype=torch.float64), torch.as_tensor(b, dtype=torch.float64)
    return a.shape == b.shape and bool(((a - b).abs() <= CAMERA_TOL * (1 + b.abs())).all())


@register("baseline", "external_renders")
class ExternalRenders(ReconstructionMethod):
    """Renders made elsewhere for a ``moremouse-export-eval`` export (layout: module doc, docs/methods.md).

    Args:
        root: the renders folder (holding a copy of the export's manifest.json).
        label: name in the tables (default "external (<folder name>)").
        resize: resample renders whose size differs from their camera's (default: refuse them).
        mask_threshold: colour distance to the background above which a pixel counts as
            foreground, for renders with neither a mask file nor alpha.
        generation, body, pose_prior: the evaluated dataset's configs (given by moremouse-eval);
            the export's ``dataset_id`` must match them.
    """

    uses_image = True  # the renders come from the real input images ...
    supports_controls = False  # ... only: the blank / shuffled inputs were never rendered
    needs_scene = True

    def __init__(self, root: str, label: Optional[str] = None, resize: bool = False, mask_threshold: float = 0.04,
                 generation: Any = None, body: Any = None, pose_prior: Any = None) -> None:
        from ..utils.images import background_color
        from ..evaluation.export import dataset_id

        self.root = Path(root).expanduser()
        self.manifest = read_export_manifest(self.root)
        if generation is not None and body is not None and pose_prior is not None:
            mine = dataset_id(generation, body, pose_prior)
            if mine != self.manifest.get("dataset_id"):
                raise ConfigError(f"{self.root}: renders exported for dataset {self.manifest.get('dataset_id')!r}, "
                                  f"this evaluation's dataset is {mine!r}; export again for it with moremouse-export-eval")
        self.scenes = {int(s["scene"]): s for s in self.manifest["scenes"]}
        missing = _missing(self.root, self.manifest["scenes"], "rgb")
        if missing:
            raise InputNotFoundError(f"{self.root}: {len(missing)} render(s) missing, e.g. {', '.join(missing[:3])} "
                                     f"(every exported scene and view needs one)")
        n_views = sum(len(s["target_views"]) for s in self.manifest["scenes"])
        lacking = _missing(self.root, self.manifest["scenes"], "embedding")
        if lacking and len(lacking) != n_views:
            raise InputNotFoundError(f"{self.root}: embedding renders for some views only; {len(lacking)} missing, "
                                     f"e.g. {', '.join(lacking[:3])} (give all or none)")
        self.has_embedding = not lacking
        self.resize, self.mask_threshold = bool(resize), float(mask_threshold)
        self.background = torch.tensor(background_color(self.manifest.get("background", "white")))
        self.label = label or f"external ({self.root.name})"

    # -- checks -------------------------------------------------------------------------------
    def _scene(self, scene: Optional[int], target_views: Optional[Sequence[int]]) -> Dict[str, Any]:
        if scene is None or target_views is None:
            raise ConfigError("external_renders needs scene= and target_views= (moremouse-eval passes them)")
        rec = self.scenes.get(int(scene))
        if rec is None:
            raise ConfigError(f"{self.root}: scene {scene} was not exported ({len(self.scenes)} scenes: "
                              f"{', '.join(str(s) for s in list(self.scenes)[:6])}...); evaluate with the export's "
                              f"eval.max_scenes={self.manifest['eval'].get('max_scenes')}")
        extra = sorted(set(int(v) for v in target_views) - set(rec["target_views"]))
        if extra:
            raise ConfigError(f"{self.root}: scene {scene} views {extra} were not exported (exported: "
                              f"{rec['target_views']}); evaluate with the export's eval.seed={self.manifest['eval']['seed']}")
        return rec

    def _check_cameras(self, rec: Dict[str, Any], cameras: Cameras, views: Sequence[int],
                       input_camera: Optional[Cameras]) -> None:
        h, w = rec["target_size"]
        if (cameras.height, cameras.width) != (h, w) and not self.resize:
            raise ConfigError(f"{self.root}: exported for {w}x{h} targets, the evaluation asks {cameras.width}x"
                              f"{cameras.height}; export again with this eval.resolution, or set resize: true")
        exported = Cameras(torch.tensor([c["K"] for c in rec["target_cameras"]]), torch.tensor(
            [c["R"] for c in rec["target_cameras"]]), torch.tensor([c["t"] for c in rec["target_cameras"]]), w, h)
        exported = exported.resized(cameras.width, cameras.height)
        pos = [rec["target_views"].index(int(v)) for v in views]
        bad = [int(v) for v, j, i in zip(views, pos, range(len(views))) if not (
            _close(cameras.K[i].cpu(), exported.K[j]) and _close(cameras.R[i].cpu(), exported.R[j])
            and _close(cameras.t[i].cpu(), exported.t[j]))]
        cam = rec["input_camera"]
        if input_camera is not None and not (_close(input_camera.K[0].cpu(), cam["K"]) and _close(
                input_camera.R[0].cpu(), cam["R"]) and _close(input_camera.t[0].cpu(), cam["t"])):
            bad.append(f"input view {cam['view']}")
        if bad:
            raise ConfigError(f"{self.root}: scene {rec['scene']} cameras {bad} differ from the exported ones; evaluate "
                              f"with the export's eval settings {self.manifest['eval']}")

    # -- reading ------------------------------------------------------------------------------
    def _fit(self, img: np.ndarray, path: Path, height: int, width: int) -> Tensor:
        x = torch.from_numpy(np.ascontiguousarray(img, dtype=np.float32))
        if x.shape[:2] == (height, width):
            return x
        if not self.resize:
            raise InputError(f"{path}: {x.shape[1]}x{x.shape[0]} pixels, its camera is {width}x{height}; render at "
                             f"the exported size, or set resize: true")
        x = F.interpolate(x.permute(2, 0, 1)[None], size=(height, width), mode="bilinear", antialias=True,
                          align_corners=False)
        return x[0].permute(1, 2, 0).clamp(0, 1)

    def _read_view(self, folder: Path, view: int, height: int, width: int) -> Dict[str, Tensor]:
        from ..evaluation.export import render_files
        from ..utils.images import read_image

        names = render_files(view)
        path = folder / names["rgb"]
        img = self._fit(read_image(path, "external render", channels=None), path, height, width)
        c = img.shape[-1]
        rgb = img[..., :3] if c >= 3 else img[..., :1].expand(height, width, 3)
        alpha = img[..., -1:] if c in (2, 4) else None
        if alpha is not None:
            rgb = rgb * alpha + self.background * (1 - alpha)
        if (folder / names["mask"]).is_file():
            mask = self._fit(read_image(folder / names["mask"], "external mask", channels=1), folder / names["mask"],
                             height, width)
        elif alpha is not None:
            mask = alpha
        else:
            mask = ((rgb - self.background).abs().amax(-1, keepdim=True) > self.mask_threshold).float()
        out = {"rgb": rgb.clamp(0, 1), "mask": mask.clamp(0, 1)}
        if self.has_embedding:
            p = folder / names["embedding"]
            out["embedding"] = self._fit(read_image(p, "external embedding", channels=3), p, height, width)
        return out

    @torch.no_grad()
    def predict(self, input_rgb: Tensor, input_mask: Tensor, cameras: Cameras, input_camera: Optional[Cameras] = None,
                scene: Optional[int] = None, target_views: Optional[Sequence[int]] = None) -> Dict[str, Tensor]:
        """The renders of dataset scene ``scene``'s views ``target_views`` (one per camera of
        ``cameras``, (V,H,W,C) at the cameras' size); the image inputs are not read."""
        rec = self._scene(scene, target_views)
        if len(target_views) != len(cameras):
            raise ConfigError(f"external_renders: {len(target_views)} target_views for {len(cameras)} cameras")
        self._check_cameras(rec, cameras, target_views, input_camera)
        views = [self._read_view(self.root / rec["dir"], int(v), cameras.height, cameras.width) for v in target_views]
        return {k: torch.stack([v[k] for v in views]) for k in views[0]}


__all__ = ["ExternalRenders", "read_export_manifest"]
