"""Public entry points: compute an embedding, cache it per mesh, colour a body model's vertices."""

from __future__ import annotations

import hashlib
import json
import logging
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Dict, Mapping, Optional, Union

import numpy as np
import torch

from ..errors import ConfigError
from ..registry import build
from ..utils.paths import atomic_path, cache_dir
from .colors import embedding_to_colors
from .geodesic import geodesic_matrix
from .mds import classical_mds, pair_stats, threads_for
from .mesh import as_mesh_arrays, split_components

log = logging.getLogger(__name__)

#: Bumped when a change alters results, so stale cache entries are not reused.
CACHE_VERSION = 1


@dataclass
class EmbeddingResult:
    """Geodesic embedding of one mesh.

    Attributes:
        embedding: (V,3) float32 E, in the mesh's length unit.
        colors: (V,3) float32 RGB in [0,1] (H = PCA₁, S = PCA₂, V = 1).
        stress: normalized stress sqrt(Σ(d_E − G)² / ΣG²) over all pairs i ≠ j.
        correlation: Pearson r between d_E and G over all pairs i ≠ j.
        method: geodesic method + objective, e.g. "heat+stress".
        seconds: total compute time (the stored one when loaded from cache).
        timings: seconds per stage (geodesics, mds, refine, stats).
        history: normalized stress during refinement (first = after MDS).
        num_components: connected components joined by bridges.
    """

    embedding: np.ndarray
    colors: np.ndarray
    stress: float
    correlation: float
    method: str
    seconds: float
    timings: Dict[str, float] = field(default_factory=dict)
    history: list = field(default_factory=list)
    num_components: int = 1


def _loss_cfg(loss: Union[str, Mapping[str, Any]]) -> Dict[str, Any]:
    cfg = {"name": loss} if isinstance(loss, str) else dict(loss)
    if "name" not in cfg:
        raise ConfigError(f"loss config needs a 'name' (an embedding_loss key), got {cfg}")
    return cfg


def _progress_logger(step: float = 0.2):
    """callback(done, total) logging about every ``step`` of the way (geodesics take a while)."""
    state = {"next": step, "t0": time.perf_counter()}

    def report(done: int, total: int) -> None:
        if done >= state["next"] * total:
            log.info("geodesics: %d / %d rows (%.0fs)", done, total, time.perf_counter() - state["t0"])
            while state["next"] * total <= done:
                state["next"] += step

    return report


def compute_embedding(vertices, faces, method: str = "heat", t_coef: float = 1.0,
                      loss: Union[str, Mapping[str, Any]] = "stress", dim: int = 3, block: int = 1024,
                      hue_range=(0.0, 0.8), saturation_range=(0.25, 1.0), percentile: float = 0.0) -> EmbeddingResult:
    """Geodesics -> classical MDS -> stress refinement -> colours (no caching).

    Args:
        vertices: (V,3) np/torch; faces: (F,3) triangles.
        method: geodesic method, "heat" or "dijkstra".
        loss: an ``embedding_loss`` key or ``{name: key, **options}`` (e.g. iterations).
        dim: embedding dimension (the paper uses 3).
        hue_range, saturation_range, percentile: see :func:`embedding_to_colors`.
    """
    v, f = as_mesh_arrays(vertices, faces)
    lcfg = _loss_cfg(loss)
    objective = build("embedding_loss", lcfg.pop("name"), **lcfg)
    timings: Dict[str, float] = {}
    t = time.perf_counter()
    comps = split_components(v, f)
    G = geodesic_matrix(v, f, method=method, t_coef=t_coef, components=comps, progress=_progress_logger())
    timings["geodesics"] = time.perf_counter() - t
    with threads_for(len(v)):
        t = time.perf_counter()
        E0 = classical_mds(G, dim=dim, block=block)
        timings["mds"] = time.perf_counter() - t
        t = time.perf_counter()
        E, history = objective.refine(E0, G)
        timings["refine"] = time.perf_counter() - t
        t = time.perf_counter()
        stats = pair_stats(E, G, block)
        timings["stats"] = time.perf_counter() - t
    del G
    name = type(objective).__name__
    log.info("embedding (%d verts, %d components, %s): normalized stress %.4f, correlation %.4f, %s",
             len(v), len(comps), name, stats.normalized_stress, stats.correlation,
             ", ".join(f"{k} {s:.1f}s" for k, s in timings.items()))
    return EmbeddingResult(
        embedding=E.astype(np.float32),
        colors=embedding_to_colors(E, hue_range, saturation_range, percentile),
        stress=stats.normalized_stress, correlation=stats.correlation,
        method=f"{method}+{_loss_cfg(loss)['name']}", seconds=float(sum(timings.values())),
        timings=timings, history=[float(h) for h in history], num_components=len(comps))


def cache_path(mesh_key: str, method: str = "heat", t_coef: float = 1.0, loss: Union[str, Mapping] = "stress",
               dim: int = 3, root: Optional[Path] = None) -> Path:
    """Cache file for one mesh + the options that change the embedding (colour options do not)."""
    ident = json.dumps({"mesh": mesh_key, "method": method, "t_coef": float(t_coef), "loss": _loss_cfg(loss),
                        "dim": int(dim), "version": CACHE_VERSION}, sort_keys=True)
    digest = hashlib.sha1(ident.encode()).hexdigest()[:16]
    return Path(root or cache_dir("embeddings")) / f"{mesh_key}_{digest}.npz"


def cached_embedding(vertices, faces, mesh_key: str, cache: bool = True, root: Optional[Path] = None,
                     **opts) -> EmbeddingResult:
    """:func:`compute_embedding` with an on-disk cache keyed by ``mesh_key`` + options.

    A hit loads the stored embedding (no geodesics are computed) and re-derives the colours, so
    colour options can change freely. Writes are atomic (temp file + rename).
    """
    color_keys = ("hue_range", "saturation_range", "percentile")
    color_opts = {k: opts[k] for k in color_keys if k in opts}
    key_opts = {k: opts[k] for k in ("method", "t_coef", "loss", "dim") if k in opts}
    path = cache_path(mesh_key, root=root, **key_opts)
    if cache and path.is_file():
        try:
            with np.load(path, allow_pickle=False) as z:
                E = z["embedding"]
                meta = json.loads(str(z["meta"]))
            if len(E) != len(as_mesh_arrays(vertices, faces)[0]):
                raise ValueError(f"cached embedding has {len(E)} rows")
            log.info("embedding loaded from cache %s", path)
            return EmbeddingResult(embedding=E, colors=embedding_to_colors(E, **color_opts), **meta)
        except (OSError, KeyError, ValueError) as exc:  # corrupt / stale entry: recompute
            log.warning("ignoring unreadable embedding cache %s (%s)", path, exc)
    res = compute_embedding(vertices, faces, **opts)
    if cache:
        meta = {k: getattr(res, k) for k in ("stress", "correlation", "method", "seconds", "timings", "history",
                                             "num_components")}
        with atomic_path(path) as tmp, open(tmp, "wb") as fh:
            np.savez(fh, embedding=res.embedding, meta=np.array(json.dumps(meta)))
    return res


def vertex_embedding_colors(body, cache: bool = True, **opts) -> torch.Tensor:
    """Per-vertex embedding colours of a body model's rest mesh (cached by ``body.mesh_key()``).

    Args:
        body: a :class:`moremouse.body.base.BodyModel` (uses rest_vertices, faces, mesh_key()).
        opts: options of :func:`compute_embedding`.
    Returns:
        (V,3) float32 tensor in [0,1], on the body's device.
    """
    res = cached_embedding(body.rest_vertices, body.faces, body.mesh_key(), cache=cache, **opts)
    return torch.from_numpy(res.colors).to(body.rest_vertices.device)
