"""The MoReMouse LightningModule: image -> triplane LRM -> NeRF views, paper losses and schedule.

Stage 1 of the paper (NeRF volume rendering). Each training sample is one scene of the dense-view
dataset: a preprocessed input view and V target views with their cameras (see
:class:`moremouse.data.dataset.DenseViewDataset`).
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any, Dict, Optional

import lightning as L
import torch

from ..errors import ConfigError
from ..losses import CompositeLoss
from ..metrics import psnr
from ..models import MoReMouseNet
from ..registry import register
from ..utils.config import plain_dict as _plain
from ..utils.images import save_png, tile_grid
from .optim import lightning_optimizers
from .rng import RngCheckpointMixin
from .targets import (flatten_views, gather_pixels, resize_targets, sample_patches, sample_pixels, surface_samples,
                      target_cameras)

log = logging.getLogger(__name__)


@register("system", "moremouse")
class MoReMouseSystem(RngCheckpointMixin, L.LightningModule):
    """MoReMouse stage-1 training: triplane LRM + NeRF with the paper's composite loss.

    Args:
        model: ``configs/model/*.yaml`` node (encoder/decoder/field/renderer + render hints).
        loss: ``configs/loss/*.yaml`` node (``terms`` with weights).
        optim: ``{lr, weight_decay, betas, warmup_steps, total_steps, min_lr_ratio}``.
        visuals: ``{out_dir, max_scenes}`` for validation image grids (None out_dir = no PNGs).
        fg_ray_fraction: with random-ray (or patch) training, the share of rays (patch centres)
            drawn from the target silhouettes (dilated by 2 px); the rest is uniform over the image.
    """

    def __init__(self, model: Any, loss: Any, optim: Any, visuals: Optional[Any] = None,
                 fg_ray_fraction: float = 0.5) -> None:
        super().__init__()
        self.save_hyperparameters({"model": _plain(model), "loss": _plain(loss), "optim": _plain(optim),
                                   "visuals": _plain(visuals), "fg_ray_fraction": fg_ray_fraction})
        self.fg_ray_fraction = float(fg_ray_fraction)
        self.net = MoReMouseNet.from_config(model)
        self.criterion = CompositeLoss.from_config(loss)
        self.optim_cfg = _plain(optim)
        self.visuals = _plain(visuals)
        self.render_resolution = self.net.render_resolution
        self.rays_per_view = self.net.rays_per_view
        self.patch_size, self.patch_stride = self.net.patch_size, self.net.patch_stride
        image_terms = self.criterion.image_terms
        if self.rays_per_view and image_terms:
            raise ConfigError(f"model.rays_per_view renders scattered pixels, but the loss terms {image_terms} need "
                             "images: set model.rays_per_view=null and model.patch_size (random crops) or "
                             "leave both null (whole renders), or drop those terms (weight 0)")
        # points per scene that a surface_color term asks for (0: no term of that kind)
        self.surface_samples = max([int(getattr(t, "surface_samples", 0)) for t in self.criterion.terms.values()] + [0])
        self._val_batch: Optional[Dict[str, torch.Tensor]] = None
        self._val_psnr: list = []

    # -- forward ------------------------------------------------------------------------------
    def forward(self, images: torch.Tensor, cameras, pixels: Optional[torch.Tensor] = None) -> Dict[str, torch.Tensor]:
        """images (B,H,W,3) preprocessed inputs -> dict of (B,V,H,W,k) renders (see MoReMouseNet)."""
        return self.net(images, cameras, pixels)

    def _render_batch(self, batch: Dict[str, torch.Tensor], random_rays: bool):
        """Predictions and matching targets, both {key: (B,V,h,w,C)}.

        ``random_rays``: render the training subset of each target view at its native resolution
        (``rays_per_view`` pixels as an n×1 image, or one ``patch_size``² patch); otherwise whole
        views at ``render_resolution``².
        """
        tri = self.net.encode(batch["input_rgb"], batch["input_K_pre"], batch["input_t"], batch["input_R"])
        if random_rays:
            b, v, h, w, _ = batch["target_rgb"].shape
            common = dict(device=tri.device, mask=batch["target_mask"], fg_fraction=self.fg_ray_fraction)
            if self.patch_size:
                pix, idx = sample_patches(b, v, h, w, int(self.patch_size), self.patch_stride, **common)
                shape = (int(self.patch_size), int(self.patch_size))
            else:
                pix, idx = sample_pixels(b, v, h, w, int(self.rays_per_view), **common)
                shape = (idx.shape[-1], 1)  # an n×1 'image' per view
            cams = target_cameras(batch)
            pred = self.net.render_world(tri, cams, batch["input_R"], pix)
            pred = {k: x.reshape(b, v, *shape, x.shape[-1]) if x.dim() > 2 else x for k, x in pred.items()}
            full = {k: batch[f"target_{k}"] for k in ("rgb", "mask", "depth", "embedding", "normal")
                    if f"target_{k}" in batch}
            target = {k: x.reshape(b, v, *shape, x.shape[-1]) for k, x in gather_pixels(full, idx).items()}
        else:
            cams = target_cameras(batch, self.render_resolution)
            pred = self.net.render_world(tri, cams, batch["input_R"])
            target = resize_targets(batch, self.render_resolution)
        if self.surface_samples:
            pred["surface_features"], target["surface_features"] = self._surface_features(tri, batch)
        return pred, target

    def _surface_features(self, tri: torch.Tensor, batch: Dict[str, torch.Tensor]):
        """The field's features (B, n, 3+E) at n target-surface points per scene and their target
        colours (the ``surface_color`` term; see :func:`~.targets.surface_samples`)."""
        keys = ("rgb", "embedding") if self.net.embedding_channels else ("rgb",)
        points, colours = surface_samples(batch, self.surface_samples, keys)
        if self.net.frame == "input_view":  # X_model = R_input · X_world
            points = points @ batch["input_R"].to(points).transpose(-1, -2)
        feats = self.net.conditioned_field(tri)(tri, points, heads=["features"])["features"]
        return feats[..., :colours.shape[-1]], colours.to(feats)  # data without embedding targets: RGB only

    # -- steps --------------------------------------------------------------------------------
    def training_step(self, batch: Dict[str, torch.Tensor], batch_idx: int) -> torch.Tensor:
        pred, target = self._render_batch(batch, random_rays=bool(self.rays_per_view or self.patch_size))
        total, terms = self.criterion(*objective_inputs(pred, target))
        bs = batch["input_rgb"].shape[0]
        self.log("train/loss", total, prog_bar=True, batch_size=bs)
        for k, val in terms.items():
            if k != "total":
                self.log(f"train/{k}", val, batch_size=bs)
        if "num_faces" in pred:  # explicit-mesh stage: surface size and scenes without a surface
            self.log("train/num_faces", pred["num_faces"].mean(), batch_size=bs)
            self.log("train/empty_scenes", pred["empty"].float().sum(), batch_size=bs)
        return total

    def validation_step(self, batch: Dict[str, torch.Tensor], batch_idx: int) -> None:
        pred, target = self._render_batch(batch, random_rays=False)
        p, t = flatten_views(pred), flatten_views(target)
        value = psnr(p["rgb"].clamp(0, 1), t["rgb"]).mean()
        self._val_psnr.append(float(value))
        self.log("val/psnr", value, prog_bar=True, batch_size=batch["input_rgb"].shape[0])
        total, _ = self.criterion(*objective_inputs(pred, target))
        self.log("val/loss", total, batch_size=batch["input_rgb"].shape[0])
        if batch_idx == 0:
            self._val_batch = {"input": batch["input_rgb"].detach().cpu(),
                               **{f"pred_{k}": pred[k].detach().cpu() for k in ("rgb", "embedding") if k in pred},
                               **{f"gt_{k}": target[k].detach().cpu() for k in ("rgb", "embedding") if k in target}}

    def on_validation_epoch_end(self) -> None:
        out_dir = self.visuals.get("out_dir")
        if self._val_batch is None or not out_dir or self.trainer.sanity_checking:
            return
        if self.trainer.is_global_zero:
            path = Path(out_dir) / f"val_step{self.global_step:07d}.png"
            save_png(path, validation_grid(self._val_batch, int(self.visuals.get("max_scenes", 4))))
        self._val_batch = None

    # -- optimisation -------------------------------------------------------------------------
    def configure_optimizers(self):
        return lightning_optimizers(self, self.optim_cfg, lr=1e-5, weight_decay=0.05, betas=(0.9, 0.95),
                                    warmup_steps=3000)


def with_scene_terms(flat: Dict[str, torch.Tensor], pred: Dict[str, torch.Tensor]) -> Dict[str, torch.Tensor]:
    """``flat`` plus the per-scene (B,) values of ``pred`` (the DMTet regularisers), which
    :func:`flatten_views` drops."""
    return {**flat, **{k: x for k, x in pred.items() if torch.is_tensor(x) and x.dim() == 1}}


def objective_inputs(pred: Dict[str, torch.Tensor], target: Dict[str, torch.Tensor]):
    """(pred, target) of :meth:`_render_batch` -> what the loss terms see: the views flattened
    (B·V, h, w, C), the per-scene values (B,) and the surface samples (B, n, C) kept as they are."""
    p, t = with_scene_terms(flatten_views(pred), pred), flatten_views(target)
    if "surface_features" in pred and "surface_features" in target:
        p["surface_features"], t["surface_features"] = pred["surface_features"], target["surface_features"]
    return p, t


def validation_grid(vb: Dict[str, torch.Tensor], max_scenes: int = 4):
    """Rows per scene: input | predicted novel views | ground truth, then the same for the embedding."""
    rows = []
    n = min(max_scenes, vb["input"].shape[0])
    for i in range(n):
        row = [vb["input"][i]]
        for key in ("rgb", "embedding"):
            if f"pred_{key}" in vb and f"gt_{key}" in vb:
                row += [x.clamp(0, 1) for x in vb[f"pred_{key}"][i]]
                row += list(vb[f"gt_{key}"][i])
        rows.append(row)
    return tile_grid(rows)
