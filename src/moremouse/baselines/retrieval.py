"""Nearest-neighbour references over the dataset's own training poses (issue #19; Tatarchenko et al.,
"What Do Single-view 3D Reconstruction Networks Learn?", CVPR 2019: a single-view reconstructor
must beat retrieval).

* ``retrieval`` reads one input view: the silhouette of every training pose, seen from the input
  camera, is scored by its IoU with the input mask; the best pose is rendered in the target cameras.
* ``retrieval_oracle`` reads the ground truth instead: the training pose whose silhouettes best match
  the true masks of the target views (mean IoU over them). No lookup over these poses matches the
  target silhouettes better, so it bounds what retrieval (or any pose lookup) could reach.

Candidates: the pose-sequence frames of the dataset's training split
(:func:`~moremouse.baselines.mean_target.training_frames`), posed and rendered by the dataset's own
scene source (its body, pose prior, centring and renderer), so a retrieved pose is rendered exactly
as the dataset renders that frame. Ties break to the lowest frame index. ``docs/methods.md``,
"Retrieval references", has the cost per input on the embedded default.
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass
from typing import Any, Dict, List, Optional, Sequence, Tuple

import torch
import torch.nn.functional as F
from torch import Tensor

from ..cameras import Cameras
from ..errors import ConfigError
from ..metrics.image import mask_iou
from ..registry import register
from .base import ReconstructionMethod, input_view_mask
from .mean_target import camera_key, training_source


@dataclass
class RetrievalMatch:
    """The retrieved training pose: its ``frame``, its ``score`` (IoU: retrieval in the input view,
    the oracle the mean over the target views) and ``scores`` (N,) of every candidate, in the
    order of :attr:`TrainingPoses.frames`."""

    frame: int
    score: float
    scores: Tensor


def search_shape(height: int, width: int, size: Optional[int]) -> Tuple[int, int]:
    """(h, w) of a silhouette search over H x W images: the longer side ``size`` (never above the
    images' own), the aspect ratio kept; None = (H, W)."""
    if size is None or int(size) >= max(height, width):
        return int(height), int(width)
    s = int(size) / max(height, width)
    return max(1, round(height * s)), max(1, round(width * s))


def area_resize(masks: Tensor, height: int, width: int) -> Tensor:
    """(..., H, W) float masks area-averaged to (..., height, width) (unchanged at their own size)."""
    if tuple(masks.shape[-2:]) == (height, width):
        return masks
    lead = masks.shape[:-2]
    flat = masks.reshape(-1, 1, *masks.shape[-2:]).float()
    return F.interpolate(flat, size=(height, width), mode="area").reshape(*lead, height, width)


class TrainingPoses:
    """The dataset's training poses as lookup candidates: their silhouettes from any cameras, the
    best-scoring one, and one pose's renders.

    Args:
        source: the dataset's scene source (``render_scene(frame, cameras)``). With
            ``scene_vertices(frame)`` and ``body.faces`` (``mesh_body``) a silhouette is the hard
            coverage of the posed mesh (:func:`moremouse.render.mesh.silhouette_masks`: the
            renderer's z-buffer pass, no shading), the posed vertices of all candidates computed once
            and cached; other sources (e.g. ``agam``) give their rendered masks > 0.5.
        frames: candidate frames (kept sorted: the first of equal scores is the lowest frame).
    """

    def __init__(self, source: Any, frames: Sequence[int]) -> None:
        self.source = source
        self.frames: List[int] = sorted({int(f) for f in frames})
        if not self.frames:
            raise ConfigError("retrieval: no training frames to search")
        faces = getattr(getattr(source, "body", None), "faces", None)
        self.meshes = hasattr(source, "scene_vertices") and faces is not None
        self._vertices: Optional[Tensor] = None
        self._cull: Optional[bool] = None

    def __len__(self) -> int:
        return len(self.frames)

    def vertices(self) -> Tensor:
        """(N,V,3) posed scene-frame vertices of every candidate (on the source's device; cached)."""
        if self._vertices is None:
            self._vertices = torch.stack([self.source.scene_vertices(f).detach() for f in self.frames])
        return self._vertices

    @torch.no_grad()
    def silhouettes(self, cameras: Cameras) -> Tensor:
        """(N, C, H, W) bool CPU silhouettes of every candidate in each of the C ``cameras``."""
        if not self.meshes:
            return torch.stack([self.source.render_scene(f, cameras)["mask"][..., 0].cpu() > 0.5 for f in self.frames])
        from ..render.mesh import is_closed, silhouette_masks

        verts = self.vertices()
        faces = self.source.body.faces.to(verts.device)
        if self._cull is None:
            self._cull = is_closed(faces)
        cams = cameras.to(verts.device)
        return torch.stack([silhouette_masks(v, faces, cams, cull=self._cull).cpu() for v in verts])

    def best(self, scores: Tensor) -> RetrievalMatch:
        """The highest of ``scores`` (N,), ties to the lowest frame."""
        scores = scores.detach().double().cpu()
        i = int(torch.nonzero(scores == scores.max())[0, 0])
        return RetrievalMatch(self.frames[i], float(scores[i]), scores)

    @torch.no_grad()
    def render(self, frame: int, cameras: Cameras) -> Dict[str, Any]:
        """``rgb``, ``mask``, ``embedding`` (V,H,W,C) of ``frame`` as the dataset renders it and,
        for mesh sources, its ``mesh`` (posed vertices and faces, scene frame); CPU tensors."""
        out = self.source.render_scene(int(frame), cameras)
        res: Dict[str, Any] = {k: out[k].detach().float().cpu() for k in ("rgb", "mask", "embedding")}
        if self.meshes:
            res["mesh"] = {"vertices": self.vertices()[self.frames.index(int(frame))].float().cpu(),
                           "faces": self.source.body.faces.detach().long().cpu()}
        return res


def _search_size(value: Any) -> Optional[int]:
    if value is None:
        return None
    if isinstance(value, bool) or int(value) < 1:
        raise ConfigError(f"retrieval: search_size must be a positive number of pixels or null, got {value!r}")
    return int(value)


@register("baseline", "retrieval")
class RetrievalBaseline(ReconstructionMethod):
    """Single-image nearest-neighbour lookup over the dataset's own training poses.

    For every input: each training pose (the pose-sequence frames of the training split, all of them
    by default: 100 on the embedded default) is rendered as a silhouette in the input camera (its
    pose in the scene frame and its preprocessed intrinsics ``A·K``, at ``search_size``), scored by
    mask IoU with the input mask (binarised at 0.5, area-resampled to the search size), and the best
    one (ties: the lowest frame index) is rendered in the target cameras by the dataset's own scene
    source: ``rgb``, ``mask``, ``embedding`` and the posed ``mesh`` (scene frame).

    It reads the mask only (``uses_image`` True, so the blank / shuffled input controls run; the
    blank control keeps the real mask, so retrieval's blank run equals its real run by
    construction and only the shuffled control measures it). It needs the input camera's pose in
    the scene frame: the evaluation passes the true camera (a later issue estimates it);
    ``input_camera=None`` raises an :class:`~moremouse.errors.InputError`.

    Cost: one silhouette per training pose per input (the posed vertices are computed once and
    cached; the last ``cache_size`` searches are reused, so the blank control, and a shuffled input
    that is another scene's real input, cost only their target renders), then one render of the
    retrieved pose. Embedded default (100 poses, 64² input, 3 targets of 128², 1 thread of a loaded
    2-core CPU): 0.38-0.59 s per input, of which the target render about 0.03 s; with
    ``search_size: 32`` 0.33 s (the rasterizer's per-face setup dominates, not the pixels).

    Args:
        body, pose_prior, generation: the dataset's configs (scene context).
        num_frames: candidates, evenly spread over the training frames; None = all of them.
        search_size: longer side (pixels) of the search silhouettes; None = the input's own size.
        scene_source: an already built scene source instead of the dataset's.
        device: where the scene source renders (default: CUDA when available).
        cache_size: searches remembered (keyed on the binarised search mask and the camera).
    """

    label = "retrieval (nearest training pose to the input mask)"
    uses_image = True

    def __init__(self, body: Any = None, pose_prior: Any = None, generation: Any = None,
                 num_frames: Optional[int] = None, search_size: Optional[int] = None, scene_source: Any = None,
                 device: Optional[str] = None, cache_size: int = 128) -> None:
        frames, source = training_source("retrieval", body, pose_prior, generation, num_frames, scene_source, device)
        self.poses = TrainingPoses(source, frames)
        self.search_size = _search_size(search_size)
        self.cache_size = max(0, int(cache_size))
        self._cache: "OrderedDict[bytes, RetrievalMatch]" = OrderedDict()
        self.last_match: Optional[RetrievalMatch] = None

    def match(self, input_mask: Tensor, input_camera: Optional[Cameras]) -> RetrievalMatch:
        """The training pose whose silhouette in ``input_camera`` best matches ``input_mask``."""
        mask = input_view_mask("retrieval", "render the training poses' silhouettes in that camera", input_mask,
                               input_camera)
        h, w = search_shape(mask.shape[0], mask.shape[1], self.search_size)
        cam = input_camera.to("cpu").resized(w, h)
        target = area_resize(mask, h, w) > 0.5
        key = target.numpy().tobytes() + camera_key(cam, 0)
        hit = self._cache.get(key)
        if hit is None:
            sil = self.poses.silhouettes(cam)[:, 0]
            hit = self.poses.best(mask_iou(sil, target.expand_as(sil)))
            if self.cache_size:
                self._cache[key] = hit
                while len(self._cache) > self.cache_size:
                    self._cache.popitem(last=False)
        else:
            self._cache.move_to_end(key)
        return hit

    @torch.no_grad()
    def predict(self, input_rgb: Tensor, input_mask: Tensor, cameras: Cameras,
                input_camera: Optional[Cameras] = None) -> Dict[str, Tensor]:
        """The retrieved pose's ``rgb``, ``mask``, ``embedding`` (V,H,W,C) and ``mesh``; the match
        (frame, IoU, every candidate's IoU) is kept in :attr:`last_match`."""
        self.last_match = self.match(input_mask, input_camera)
        return self.poses.render(self.last_match.frame, cameras)


@register("baseline", "retrieval_oracle")
class RetrievalOracle(ReconstructionMethod):
    """ORACLE: the training pose that best matches the ground truth of the target views.

    Not a method: it reads the held-out frame's true masks (``needs_scene``: the evaluation passes
    the dataset's scene index and the target views' indices; ``data_root``: the evaluated dataset,
    from the scene context), never the input image (``uses_image`` False, no input controls).
    Every training pose (as ``retrieval``: the pose-sequence frames of the training split, rendered
    by the dataset's scene source) is scored by its mean silhouette IoU over the target views
    against the stored ground-truth masks (area-resampled to the search size, binarised at 0.5);
    the best (ties: the lowest frame index) is rendered in the target cameras. So it is the upper
    bound of any lookup over these poses on silhouettes; its PSNR is that pose's, not a bound.

    The candidates' silhouettes depend only on the camera: every camera's are rendered once and
    cached (the 4 views of the evaluation rig: 4 renders of every pose in a whole evaluation).

    Args:
        body, pose_prior, generation, data_root: the dataset's configs and folder (scene context).
        num_frames, search_size, scene_source, device: as :class:`RetrievalBaseline` (search_size:
            longer side of the target-view silhouettes; None = the cameras' size).
        cache_cameras: cameras whose candidate silhouettes are kept.
    """

    label = "retrieval oracle (ORACLE: best training pose for the true target masks)"
    uses_image = False
    needs_scene = True

    def __init__(self, body: Any = None, pose_prior: Any = None, generation: Any = None, data_root: Any = None,
                 num_frames: Optional[int] = None, search_size: Optional[int] = None, scene_source: Any = None,
                 device: Optional[str] = None, cache_cameras: int = 64) -> None:
        from ..data.dataset import DenseViewDataset

        if data_root is None:
            raise ConfigError("retrieval_oracle needs data_root (the evaluated dataset's folder) to read the target "
                              "views' ground truth; moremouse-eval and moremouse-train pass it")
        frames, source = training_source("retrieval_oracle", body, pose_prior, generation, num_frames, scene_source,
                                         device)
        self.poses = TrainingPoses(source, frames)
        self.truth = DenseViewDataset(str(data_root), "eval", num_target_views=None, target_fields=("mask",))
        self.search_size = _search_size(search_size)
        self.cache_cameras = max(1, int(cache_cameras))
        self._silhouettes: "OrderedDict[bytes, Tensor]" = OrderedDict()
        self.last_match: Optional[RetrievalMatch] = None

    def truth_masks(self, scene: int, target_views: Sequence[int], cameras: Cameras) -> Tensor:
        """(V, H0, W0) float stored ground-truth masks of ``scene``'s ``target_views`` (at the stored
        size), after checking that ``cameras`` are those views (at any image size)."""
        reader = self.truth.reader
        views = [int(v) for v in target_views]
        if not 0 <= int(scene) < len(reader):
            raise ConfigError(f"retrieval_oracle: scene {scene} is not in the eval split of {self.truth.root} "
                              f"({len(reader)} scenes)")
        stored = Cameras.from_dict(reader.meta(int(scene))["cameras"])
        if len(views) != len(cameras) or any(not 0 <= v < len(stored) for v in views):
            raise ConfigError(f"retrieval_oracle: target_views {views} do not name the {len(cameras)} camera(s) among "
                              f"the scene's {len(stored)} views")
        ref = stored[views].resized(cameras.width, cameras.height)
        if not all(torch.allclose(a.float(), b.float(), atol=1e-4, rtol=1e-5)
                   for a, b in ((ref.K, cameras.K), (ref.R, cameras.R), (ref.t, cameras.t))):
            raise ConfigError(f"retrieval_oracle: the cameras are not views {views} of scene {scene} of "
                              f"{self.truth.root}; it scores the dataset's own target views")
        return torch.from_numpy(reader.views(int(scene), views, ["mask"])["mask"]).float()[..., 0]

    def _candidates(self, cameras: Cameras) -> Tensor:
        """(N, C, h, w) candidate silhouettes in ``cameras`` (search size), cached per camera."""
        keys = [camera_key(cameras, j) for j in range(len(cameras))]
        missing = list(dict.fromkeys(k for k in keys if k not in self._silhouettes))
        if missing:
            rendered = self.poses.silhouettes(cameras[[keys.index(k) for k in missing]])
            for j, k in enumerate(missing):
                self._silhouettes[k] = rendered[:, j]
        for k in keys:
            self._silhouettes.move_to_end(k)
        out = torch.stack([self._silhouettes[k] for k in keys], 1)
        while len(self._silhouettes) > self.cache_cameras:
            self._silhouettes.popitem(last=False)
        return out

    def match(self, cameras: Cameras, scene: int, target_views: Sequence[int]) -> RetrievalMatch:
        """The training pose of the highest mean silhouette IoU over the target views."""
        cams = cameras.to("cpu")
        truth = self.truth_masks(scene, target_views, cams)
        h, w = search_shape(cams.height, cams.width, self.search_size)
        target = area_resize(truth, h, w) > 0.5  # (V,h,w)
        sil = self._candidates(cams.resized(w, h))  # (N,V,h,w)
        n, v = sil.shape[:2]
        iou = mask_iou(sil.reshape(n * v, h, w), target.expand(n, v, h, w).reshape(n * v, h, w)).view(n, v)
        return self.poses.best(iou.mean(1))

    @torch.no_grad()
    def predict(self, input_rgb: Tensor, input_mask: Tensor, cameras: Cameras, input_camera: Optional[Cameras] = None,
                scene: Optional[int] = None, target_views: Optional[Sequence[int]] = None) -> Dict[str, Tensor]:
        """The oracle pose's ``rgb``, ``mask``, ``embedding`` and ``mesh`` in ``cameras`` (views
        ``target_views`` of dataset scene ``scene``); the match is kept in :attr:`last_match`."""
        if scene is None or target_views is None:
            raise ConfigError("retrieval_oracle needs scene= and target_views= (moremouse-eval passes them to "
                              "methods with needs_scene)")
        self.last_match = self.match(cameras, int(scene), target_views)
        return self.poses.render(self.last_match.frame, cameras)


__all__ = ["RetrievalBaseline", "RetrievalMatch", "RetrievalOracle", "TrainingPoses", "area_resize", "search_shape"]
