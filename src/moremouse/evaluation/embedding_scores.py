"""Embedding scores on the synthetic held-out set: :mod:`moremouse.metrics.embedding` fed with the
dataset's own scene (the body, pose sequence and per-vertex embedding colours the views were
rendered from, rebuilt from the dataset's manifest like the ``mean_target`` reference).

The true surface point of each pixel is the posed mesh rasterized with its vertex positions as an
attribute in the scored camera (exact, at the scored resolution), not the stored float16 depth.
"""

from __future__ import annotations

from typing import Any, Dict, Mapping, Optional

import torch
from torch import Tensor

from ..cameras import Cameras
from ..metrics.embedding import EMBEDDING_KEYS, correspondence_error, masked_psnr


class EmbeddingScorer:
    """Scores predicted embedding images of the scenes of one dense-view dataset.

    Args:
        source: the dataset's scene source (``scene_vertices(frame)``, ``embedding_colors`` (N,3),
            ``renderer``, ``body.faces``, ``mm_to_unit``), e.g. from
            :func:`moremouse.data.generate.build_source`.
    """

    keys = EMBEDDING_KEYS

    def __init__(self, source: Any) -> None:
        for attr in ("scene_vertices", "embedding_colors", "renderer", "body"):
            if not hasattr(source, attr):
                raise TypeError(f"EmbeddingScorer: the scene source {type(source).__name__} has no {attr!r} "
                                "(embedding scores need a mesh scene source)")
        self.source = source
        self.vertex_colors = source.embedding_colors.detach().float().cpu()
        self.mm_per_unit = 1.0 / float(source.mm_to_unit)
        self._frame: Optional[int] = None
        self._verts: Optional[Tensor] = None
        self._points_key: Optional[tuple] = None
        self._points: Optional[Tensor] = None

    @classmethod
    def from_manifest(cls, manifest: Mapping[str, Any], device: str = "cpu") -> "EmbeddingScorer":
        from ..data.generate import build_source

        return cls(build_source(dict(manifest["generation"]), dict(manifest["body"]), dict(manifest["pose_prior"]),
                                device))

    def vertices(self, frame: int) -> Tensor:
        """(N,3) posed scene-frame vertices of ``frame`` (cached for the last frame)."""
        if self._frame != int(frame):
            self._verts, self._frame = self.source.scene_vertices(int(frame)).detach().float().cpu(), int(frame)
        return self._verts

    @torch.no_grad()
    def surface_points(self, frame: int, cameras: Cameras) -> Tensor:
        """(V,H,W,3) scene-frame surface point seen by each pixel (0 where the mesh does not cover it);
        the last frame's rasterization is reused while its cameras stay the same (every method of
        a scene is scored in the same cameras)."""
        key = (int(frame), cameras.width, cameras.height,
               *(x.detach().cpu().numpy().tobytes() for x in (cameras.K, cameras.R, cameras.t)))
        if self._points_key != key:
            self._points, self._points_key = self._rasterize_points(frame, cameras), key
        return self._points

    def _rasterize_points(self, frame: int, cameras: Cameras) -> Tensor:
        verts = self.vertices(frame)
        dev = self.vertex_colors.device
        out = self.source.renderer(verts.to(dev), self.source.body.faces.to(dev), cameras.to(dev),
                                   attributes={"position": verts.to(dev)})
        alpha = out["alpha"].float()
        return (out["position"].float() / alpha.clamp_min(1e-6) * (alpha > 1e-6)).cpu()

    def score(self, frame: int, cameras: Cameras, pred_embedding: Tensor, target_embedding: Tensor,
              target_mask: Tensor) -> Dict[str, Tensor]:
        """Per view ``{"emb_psnr": (V,), "corr_mm": (V,)}`` for predictions (V,H,W,3) in ``cameras``;
        ``target_*`` are the ground truth at the same size."""
        pts = self.surface_points(frame, cameras)
        return {"emb_psnr": masked_psnr(pred_embedding.float(), target_embedding.float(), target_mask),
                "corr_mm": correspondence_error(pred_embedding.float(), target_mask, pts, self.vertex_colors,
                                                self.vertices(frame), self.mm_per_unit)}


class LazyEmbeddingScorer:
    """Builds the :class:`EmbeddingScorer` of the dataset at ``data_root`` on first use (rebuilding
    the scene costs the body model and its embedding: only when some method renders an
    embedding); ``get()`` is None, with one warning, when the scene cannot be scored."""

    def __init__(self, data_root: str) -> None:
        self.data_root, self._scorer, self._failed = data_root, None, False

    @property
    def built(self) -> bool:
        """Whether the scorer exists (some method rendered an embedding)."""
        return self._scorer is not None

    def get(self) -> Optional[EmbeddingScorer]:
        if self._scorer is None and not self._failed:
            import logging
            from pathlib import Path

            from ..data.shards import read_manifest

            try:
                self._scorer = EmbeddingScorer.from_manifest(read_manifest(Path(self.data_root)))
            except TypeError as exc:  # e.g. a scene source without per-vertex embedding colours
                logging.getLogger(__name__).warning("embedding scores skipped: %s", exc)
                self._failed = True
        return self._scorer


class EmbeddingSuite:
    """Accumulates :meth:`EmbeddingScorer.score` per view (``values``: key -> list, NaN kept for
    views without an embedding prediction so every method's lists align with its views)."""

    def __init__(self) -> None:
        self.values: Dict[str, list] = {k: [] for k in EMBEDDING_KEYS}

    def update(self, scores: Optional[Mapping[str, Tensor]], num_views: int) -> None:
        for k in EMBEDDING_KEYS:
            vals = scores[k].tolist() if scores is not None else [float("nan")] * num_views
            self.values[k].extend(float(v) for v in vals)

    def summary(self) -> Dict[str, Optional[float]]:
        """Means over the finite values (None when none: the method renders no embedding)."""
        from ..metrics.report import _num

        out: Dict[str, Optional[float]] = {}
        for k, vals in self.values.items():
            finite = [v for v in vals if _num(v) is not None]
            out[k] = sum(finite) / len(finite) if finite else None
        return out


__all__ = ["EmbeddingScorer", "LazyEmbeddingScorer", "EmbeddingSuite"]
