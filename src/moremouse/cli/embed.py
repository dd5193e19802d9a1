"""``moremouse-embed``: geodesic surface embedding + HSV colours of a body model's rest mesh."""

from __future__ import annotations

import json
import logging
import types
from pathlib import Path

import numpy as np
from omegaconf import DictConfig, OmegaConf

from ..errors import ConfigError
from ..utils.config_checks import check_config
from ..utils.output_folders import writable_file
from ._hydra import hydra_entry

log = logging.getLogger("moremouse.embed")


def _mesh_from_cfg(cfg: DictConfig):
    """(vertices (V,3) float64, faces (F,3) int64, mesh key) from ``mesh=`` or the body config."""
    import torch

    from ..body.base import BodyModel
    from ..embedding.mesh import load_mesh_file

    if cfg.get("mesh"):
        v, f = load_mesh_file(cfg.mesh)
        v = v * float(cfg.mesh_scale)
        # Same key as a body model with this rest mesh would give (BodyModel.mesh_key reads only these).
        holder = types.SimpleNamespace(rest_vertices=torch.from_numpy(v), faces=torch.from_numpy(f))
        return v, f, BodyModel.mesh_key(holder)
    if cfg.get("body") is None:
        raise ConfigError("no mesh to embed: give body=<key> or mesh=<file>")
    from ..registry import build_from_cfg

    body = build_from_cfg("body", cfg.body)
    v = body.rest_vertices.detach().cpu().double().numpy()
    f = body.faces.detach().cpu().numpy().astype(np.int64)
    return v, f, body.mesh_key()


def run(cfg: DictConfig) -> dict:
    """Embed the configured mesh, write ``out`` (.npz) and optionally a ``preview`` PNG."""
    if OmegaConf.is_missing(cfg, "out") or not cfg.out:
        raise ConfigError("out=FILE.npz is required (where to write the embedding)")
    out = Path(str(cfg.out)).expanduser()
    if out.suffix != ".npz":
        raise ConfigError(f"out must be a .npz file, got {out}")
    check_config(cfg, ["embed"])  # dim, block, ... before any work (moremouse.utils.config_checks)
    writable_file(out, "out")
    if cfg.get("preview"):
        writable_file(Path(str(cfg.preview)), "preview")
    from ..embedding import cached_embedding
    from ..embedding.preview import save_preview
    from ..utils.paths import atomic_path

    v, f, key = _mesh_from_cfg(cfg)
    if int(cfg.dim) >= len(v):
        raise ConfigError(f"dim must be below the mesh's vertex count ({len(v)}), got {cfg.dim}")
    opts = dict(method=cfg.geodesic.method, t_coef=float(cfg.geodesic.t_coef),
                loss=OmegaConf.to_container(cfg.loss, resolve=True), dim=int(cfg.dim), block=int(cfg.block),
                **OmegaConf.to_container(cfg.colors, resolve=True))
    cache_root = Path(cfg.paths.cache_dir) / "embeddings"
    res = cached_embedding(v, f, key, cache=bool(cfg.cache), root=cache_root, **opts)
    with atomic_path(out) as tmp, open(tmp, "wb") as fh:
        np.savez(fh, embedding=res.embedding, colors=res.colors, vertices=v.astype(np.float32), faces=f,
                 stress=np.float64(res.stress), correlation=np.float64(res.correlation),
                 method=np.array(res.method), history=np.asarray(res.history, dtype=np.float64),
                 timings=np.array(json.dumps(res.timings)))
    summary = {"out": str(out), "vertices": int(len(v)), "components": res.num_components, "method": res.method,
               "normalized_stress": res.stress, "correlation": res.correlation,
               "seconds": {k: round(s, 2) for k, s in res.timings.items()}}
    if cfg.get("preview"):
        summary["preview"] = str(save_preview(cfg.preview, v, f, res.colors, size=int(cfg.preview_size),
                                                  renderer=str(cfg.preview_renderer)))
    log.info("normalized stress %.4f, correlation %.4f, timings %s", res.stress, res.correlation, summary["seconds"])
    print(json.dumps(summary))
    return summary


main = hydra_entry("embed")(run)
