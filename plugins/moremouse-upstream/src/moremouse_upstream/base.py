"""Shared adapter machinery: availability status, input conversion, rendering of the outputs.

An adapter (:class:`UpstreamMethod`) declares what its upstream method needs (``PACKAGES``,
``WEIGHTS`` resolved by :meth:`weight_paths`, ``NEEDS_CUDA``) and how the method sees its input
(``FRACTION``: foreground extent / image side, ``BACKGROUND``, the :class:`~.alignment.UpstreamView`).
Its constructor raises one :class:`~.availability.UpstreamUnavailableError` line when anything is
missing; ``status(**options)`` says the same without raising (``moremouse-list baseline``).
``predict`` converts our preprocessed input (:meth:`upstream_input`), runs the method
(``run`` in the subclass), places its output in the scene frame (:func:`~.alignment.place`) and
renders it with the project's renderers (:func:`render_mesh`, :func:`render_gaussians`).
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any, Dict, List, Optional, Sequence, Tuple

import torch
from torch import Tensor

from moremouse.baselines import ReconstructionMethod
from moremouse.cameras import Cameras

from .alignment import Placement
from .availability import (Package, Weights, first_existing, hf_snapshot, missing_items, raise_if_missing,
                           short_status, upstream_dir)

#: Scene background of the dense-view data (white), used for every render.
WHITE = (1.0, 1.0, 1.0)


class UpstreamMethod(ReconstructionMethod):
    """Base class of the upstream adapters (not registered itself)."""

    key: str = "upstream"
    uses_image = True
    PACKAGES: Tuple[Package, ...] = ()
    WEIGHTS: Tuple[Weights, ...] = ()
    NEEDS_CUDA: bool = False
    #: foreground extent / image side the method expects, background it expects, input size
    FRACTION: float = 0.85
    BACKGROUND: Tuple[float, float, float] = WHITE
    INPUT_SIZE: int = 512

    # -- availability --------------------------------------------------------------------------
    @classmethod
    def weight_paths(cls, **options: Any) -> List[tuple]:
        """(Weights, resolved path or None, where it was looked for) per entry of ``WEIGHTS``."""
        return []

    @classmethod
    def extra_missing(cls, **options: Any) -> List[str]:
        """Further missing items a subclass checks (e.g. in-framework components)."""
        return []

    @classmethod
    def missing(cls, **options: Any) -> List[str]:
        """Everything this method lacks here, in check order (packages, weights, CUDA)."""
        items = missing_items(cls.PACKAGES, (), False) + cls.extra_missing(**options)
        items += missing_items((), cls.weight_paths(**options), cls.NEEDS_CUDA)
        return items

    @classmethod
    def status(cls, **options: Any) -> str:
        """``available`` or ``missing: <what>`` (no exception, nothing imported)."""
        return short_status(cls.missing(**options))

    def check_available(self, **options: Any) -> None:
        raise_if_missing(self.key, self.missing(**options))

    # -- input --------------------------------------------------------------------------------
    def upstream_input(self, input_rgb: Tensor, input_mask: Tensor) -> Tuple[Tensor, Tensor, Tensor]:
        """Our preprocessed input (H,W,3), (H,W,1) re-fitted for the method: ``INPUT_SIZE``²,
        foreground extent ``FRACTION`` of the side, background ``BACKGROUND`` -> image
        (S,S,3), mask (S,S,1) and the pixel similarity B (3,3) from our image to it."""
        from moremouse.data.preprocess import preprocess_input

        size = (self.INPUT_SIZE, self.INPUT_SIZE)
        return preprocess_input(input_rgb.float().cpu(), input_mask.float().cpu(), fraction=self.FRACTION,
                                out_size=size, background=list(self.BACKGROUND), apply_mask=True)

    @staticmethod
    def require_input_camera(key: str, input_camera: Optional[Cameras]) -> Cameras:
        if input_camera is None or len(input_camera) != 1:
            from moremouse.errors import ConfigError

            raise ConfigError(f"baseline {key!r} places its reconstruction relative to the input view: "
                              "pass input_camera (1 camera, intrinsics of the preprocessed image)")
        return input_camera


def find_file(given: Optional[str], default: Path, hub: Optional[str] = None,
              inside: Optional[str] = None) -> Tuple[Optional[Path], str]:
    """Where a weight file is: the file an option names (``given``; with ``inside``, a folder that
    holds the file ``inside``), else ``default`` (the file, or with ``inside`` the folder), else, with
    ``hub``, the Hugging Face cache's snapshot of repository ``hub`` (file ``inside`` or
    ``default.name``) -> (the existing file or None, where it was looked for)."""
    name = inside or default.name
    if given:
        candidates = [f"{given}/{inside}" if inside else given]
    else:
        candidates = [default / inside if inside else default] + ([hf_snapshot(hub, name)] if hub else [])
    where = given or (f"{default} (or the Hugging Face cache)" if hub else str(default))
    return first_existing(candidates), where


def repository(repo_dir: Optional[str], name: str, marker: str, download: str) -> Tuple[Path, tuple]:
    """An upstream clone (``repo_dir``, else ``upstream_dir(name)``) recognised by the file ``marker``
    (a path relative to the clone) -> (its root, the ``weight_paths`` entry of option ``repo_dir``)."""
    root = Path(repo_dir).expanduser() if repo_dir else upstream_dir(name)
    code = Weights("repo_dir", f"{name} ({marker})", download, kind="repository")
    return root, (code, first_existing([root / marker]), str(root))


def import_repository(marker_path: Path, marker: str) -> Path:
    """Make the clone holding ``marker_path`` (the found ``marker`` file, see :func:`repository`)
    importable: its root goes first on ``sys.path``; returns the root."""
    root = marker_path.parents[len(Path(marker).parts) - 1]
    sys.path.insert(0, str(root))
    return root


def render_mesh(vertices: Tensor, faces: Tensor, colors: Tensor, cameras: Cameras,
                placement: Placement) -> Dict[str, Tensor]:
    """An upstream mesh (vertices (N,3) in its frame, faces (F,3), vertex colours (N,3) in [0,1])
    placed in the scene and rendered by the project's mesh renderer into ``cameras`` (V views):
    ``{"rgb": (V,H,W,3), "mask": (V,H,W,1), "mesh": {...scene frame}}``."""
    from moremouse.registry import build

    v = placement.points(vertices.float().cpu())
    f = faces.long().cpu()
    out = build("renderer", "mesh")(v, f, cameras.to("cpu"), vertex_colors=colors.float().cpu().clamp(0, 1),
                                    background=WHITE)
    return {"rgb": out["rgb"].clamp(0, 1), "mask": out["alpha"].clamp(0, 1), "mesh": {"vertices": v, "faces": f}}


def render_gaussians(means: Tensor, quats: Tensor, scales: Tensor, opacities: Tensor, colors: Tensor,
                     cameras: Cameras, placement: Placement) -> Dict[str, Tensor]:
    """Upstream Gaussians (means (N,3), quats (N,4) wxyz, scales (N,3), opacities (N,), colours
    (N,3) in [0,1], all in its frame) placed in the scene and splatted by the project's Gaussian
    renderer into ``cameras``: ``{"rgb", "mask", "gaussians": {...scene frame}}``."""
    from moremouse.registry import build

    g = placement.gaussians(means.float().cpu(), quats.float().cpu(), scales.float().cpu())
    g["opacities"] = opacities.float().cpu().reshape(-1).clamp(0, 1)
    g["colors"] = colors.float().cpu().reshape(-1, 3).clamp(0, 1)
    out = build("splatter", "gaussians", backend="torch")(g["means"], g["quats"], g["scales"], g["opacities"],
                                                           g["colors"], cameras.to("cpu"),
                                                           backgrounds=torch.tensor(WHITE))
    return {"rgb": out["colors"][..., :3].clamp(0, 1), "mask": out["alpha"].clamp(0, 1), "gaussians": g}


def sh_dc_to_rgb(dc: Tensor) -> Tensor:
    """Colour of degree-0 spherical-harmonic coefficients (…,3): ``0.5 + C0 · dc`` (3DGS convention)."""
    return (0.5 + 0.28209479177387814 * dc).clamp(0, 1)


def composite(rgb: Tensor, mask: Tensor, background: Sequence[float]) -> Tensor:
    """(S,S,3) image over ``background`` with (S,S,1) mask (used for methods that want RGBA)."""
    bg = torch.tensor(list(background), dtype=rgb.dtype)
    return rgb * mask + (1 - mask) * bg


__all__ = ["UpstreamMethod", "find_file", "repository", "import_repository", "render_mesh", "render_gaussians",
           "sh_dc_to_rgb", "composite", "WHITE"]
