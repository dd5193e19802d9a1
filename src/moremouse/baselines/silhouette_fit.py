"""Classical reference: the body model's rest shape fitted to the input silhouette, then rendered.

Non-learned (issue #12): global rotation, translation, log-scale and a few group joint angles of the
dataset's body are optimised (Adam, coarse to fine) so that its soft silhouette, rendered by the
project's mesh renderer in the input camera, matches the input mask; several initial headings run
as one batch and the lowest loss wins. The fitted mesh is rendered in the target cameras exactly as
the ``template`` baseline renders its rest mesh (same scene source: renderer, texture, embedding
colours, background). It reads only the input *mask*, never the RGB pixels. Method and defaults:
``docs/silhouette_fit.md``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Dict, Optional, Sequence

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor

from ..cameras import Cameras
from ..errors import ConfigError
from ..geometry.rotations import axis_angle_to_matrix
from ..registry import build_from_cfg, register
from ..render.mesh import MeshRenderer
from .base import ReconstructionMethod, input_view_mask
from .silhouette_fit_core import (JointAngles, PosedTemplate, SilhouetteFitOptions, chamfer, initial_rotations,
                                  mask_points, place)


@dataclass
class FitResult:
    """The winning fit. rotation (3,3), translation (3,), scale () and group ``angles`` (G,A) in
    radians, θ (J,3) of the body; ``loss`` its final objective; ``iou`` the hard IoU of the fitted
    full mesh against ``mask > 0.5`` in the input view; ``init`` the index of its initial heading."""

    rotation: Tensor
    translation: Tensor
    scale: Tensor
    angles: Tensor
    theta: Tensor
    loss: float
    iou: float
    init: int


class SilhouetteFitter:
    """Batched multi-start fit of a :class:`PosedTemplate` to one mask (see :class:`SilhouetteFitOptions`)."""

    def __init__(self, posed: PosedTemplate, angles: JointAngles, opts: SilhouetteFitOptions) -> None:
        self.posed, self.angles, self.opts = posed, angles, opts
        self.renderer = MeshRenderer(soft_silhouette=True, soft_sigma=opts.soft_sigma, background=0.0)
        nv = posed.body.num_vertices
        self.cham_idx = torch.as_tensor(np.linspace(0, nv - 1, min(nv, opts.chamfer_points)).round(), dtype=torch.long)

    def _depth(self, X: Tensor, cam: Cameras) -> Tensor:
        """(...,3) world points -> (...) depth along the camera's optical axis."""
        return (X @ cam.R[0].t() + cam.t[0])[..., 2]

    def initial_translation(self, fg: Tensor, cam: Cameras) -> Tensor:
        """(3,) the mask centroid's ray at the anchor's depth (or, without an anchor, at the depth where
        the rest template's longest side spans the mask's bounding extent)."""
        ys, xs = fg.nonzero(as_tuple=True)
        c = torch.stack([xs.float().mean() + 0.5, ys.float().mean() + 0.5, torch.tensor(1.0)])
        if self.opts.anchor is not None:
            z = self._depth(torch.as_tensor(self.opts.anchor, dtype=torch.float32), cam)
        else:
            rest = self.posed.vertices(self.angles.theta(torch.zeros(1, *self.angles.shape)))[0]
            size = float((rest.amax(0) - rest.amin(0)).max())
            extent = float(max(int(xs.max() - xs.min()), int(ys.max() - ys.min())) + 1)
            z = cam.K[0, 0, 0] * size / extent
        p = torch.linalg.solve(cam.K[0], c) * z  # camera frame
        return cam.R[0].t() @ (p - cam.t[0])

    def objective(self, p: Dict[str, Tensor], R0: Tensor, target: Optional[Tensor], pts: Tensor, cam: Cameras,
                  z_anchor: Optional[Tensor]) -> Tensor:
        """(B,) loss of B candidates: Σ (alpha − target)² / Σ target over the (h,w) silhouette, or
        without a target (the chamfer-only stage) the 2-D chamfer between projected vertices and
        the mask pixels ``pts`` (P,2) (with a target: times ``chamfer_weight``), + the priors (scale,
        depth, rotation, pose)."""
        o, B = self.opts, R0.shape[0]
        R = axis_angle_to_matrix(p["omega"]) @ R0
        theta = self.angles.theta(p["u"])
        cams = cam[[0] * B]
        loss = R.new_zeros(B)
        if target is not None:
            X = place(self.posed.vertices(theta), R, p["t"], p["log_s"])
            alpha = self.renderer(X, self.posed.body.faces, cams)["alpha"][..., 0]
            loss = loss + (alpha - target).pow(2).flatten(1).sum(1) / target.sum().clamp_min(1.0)
            Xc = X[:, self.cham_idx]
        else:
            Xc = place(self.posed.vertices(theta, self.cham_idx), R, p["t"], p["log_s"])
        w_chamfer = 1.0 if target is None else o.chamfer_weight
        if w_chamfer > 0:
            uv, _ = cams.project(Xc)
            loss = loss + w_chamfer * chamfer(uv, pts) / max(cam.width, cam.height)
        loss = loss + o.scale_weight * p["log_s"][:, 0] ** 2
        d = (3 - R.diagonal(dim1=1, dim2=2).sum(1)) / 2  # 1 − cos(angle from the canonical orientation)
        c = 1 - math.cos(o.rotation_scale)
        loss = loss + o.rotation_weight * d / (d + c)
        loss = loss + o.pose_weight * self.angles.deltas(p["u"]).pow(2).sum((1, 2))
        if z_anchor is not None:
            loss = loss + o.depth_weight * ((self._depth(p["t"], cam) - z_anchor) / z_anchor) ** 2
        return loss

    def _stage(self, state: Dict[str, Tensor], R0: Tensor, mask: Tensor, cam: Cameras, res: int, steps: int,
               z_anchor: Optional[Tensor]):
        """``steps`` Adam steps of every candidate at silhouette size ``res`` (longer side; 0 = the
        chamfer term alone, no rendering, at the mask's size) -> (state, (B,) final losses)."""
        h, w = mask.shape
        if res > 0:
            h, w = (res, max(1, round(res * w / h))) if h >= w else (max(1, round(res * h / w)), res)
        cam_s = cam.resized(w, h)
        small = F.interpolate(mask[None, None], size=(h, w), mode="area")[0, 0]
        target = small if res > 0 else None
        pts = mask_points(small > 0.5, self.opts.chamfer_points)
        if pts.shape[0] == 0:  # the mask vanished at this resolution: use its brightest pixel
            pts = mask_points(small >= small.max(), 1)
        p = {k: v.detach().clone().requires_grad_(True) for k, v in state.items()}
        lr = self.opts.lr
        opt = torch.optim.Adam([{"params": [p["omega"]], "lr": lr}, {"params": [p["t"], p["log_s"]], "lr": lr / 3},
                                {"params": [p["u"]], "lr": 2 * lr}])
        sched = torch.optim.lr_scheduler.LambdaLR(opt, lambda k: 0.1 + 0.45 * (1 + np.cos(np.pi * k / max(steps, 1))))
        for _ in range(steps):
            loss = self.objective(p, R0, target, pts, cam_s, z_anchor)
            opt.zero_grad()
            loss.sum().backward()
            opt.step()
            sched.step()
        with torch.no_grad():
            loss = self.objective(p, R0, target, pts, cam_s, z_anchor)
        return {k: v.detach() for k, v in p.items()}, loss

    def fit(self, mask: Tensor, cam: Cameras) -> Dict[str, Any]:
        """mask (H,W) in [0,1] with a foreground, cam: 1 camera of that size -> the best candidate:
        ``{rotation (3,3), translation (3,), scale (), u (G,A), loss, init}``."""
        o = self.opts
        R0 = initial_rotations(o.num_yaws, o.pitches)
        B = R0.shape[0]
        t0 = self.initial_translation(mask > 0.5, cam)
        state = {"omega": torch.zeros(B, 3), "t": t0.expand(B, 3).clone(), "log_s": torch.zeros(B, 1),
                 "u": torch.zeros(B, *self.angles.shape)}
        z_anchor = None if o.anchor is None else self._depth(torch.as_tensor(o.anchor, dtype=torch.float32), cam)
        idx = torch.arange(B)
        loss = torch.zeros(B)
        with torch.enable_grad():
            for k, (steps, res) in enumerate(zip(o.steps, o.resolutions)):
                if k > 0:  # the best keep[k-1] candidates go on to the next stage
                    order = torch.argsort(loss, stable=True)[:o.keep[k - 1]]
                    idx, state = idx[order], {n: v[order] for n, v in state.items()}
                state, loss = self._stage(state, R0[idx], mask, cam, res, steps, z_anchor)
        b = int(torch.argmin(loss))
        R = axis_angle_to_matrix(state["omega"][b]) @ R0[idx[b]]
        return {"rotation": R, "translation": state["t"][b], "scale": state["log_s"][b, 0].exp(),
                "u": state["u"][b], "loss": float(loss[b]), "init": int(idx[b])}


@register("baseline", "silhouette_fit")
class SilhouetteFitBaseline(ReconstructionMethod):
    """The dataset's body fitted to the input mask in the input camera (global pose, scale, a few
    joint angles), rendered with its texture and embedding like ``template``. Reads only the mask.

    Args:
        body, source, renderer: the dataset's body, scene source and renderer configs (as ``template``).
        fit_body: body config of the mesh optimised against the mask (same skeleton as ``body``);
            ``auto``: for ``body: procedural`` the same body at about ``fit_vertices`` vertices, else
            (and with null) ``body`` itself. The final render always uses ``body``.
        joints, axes: joint groups (``body.joint_groups()``) and their angle components that are fitted.
        num_yaws, pitches: initial headings about the scene's z axis × initial pitches (radians).
        steps, resolutions: Adam steps of each stage and its silhouette size (longer side, pixels;
            0 = the chamfer term alone, without rendering, at the mask's size).
        keep: candidates carried into each later stage (one number per later stage, or one for all).
        lr: Adam learning rate of the rotation (radians); translation and log-scale lr/3, joints 2·lr.
        soft_sigma: the fitting renderer's silhouette softness (pixels).
        chamfer_weight: weight of the 2-D chamfer term (projected vertices vs mask pixels, in image
            widths) in the rendered stages; the chamfer-only stage uses it with weight 1.
        chamfer_points: vertices and mask pixels (evenly strided) the chamfer term uses.
        scale_weight, depth_weight, pose_weight: priors on log-scale², the relative depth offset² from
            ``anchor`` and Σ δ² (per-joint delta angles).
        rotation_weight, rotation_scale: robust prior towards the scene's canonical orientation (the
            template's), ``w · d / (d + 1 − cos c)`` with d = 1 − cos(angle): quadratic within about
            ``c`` radians, at most ``w`` far away, so a clear silhouette can still turn the mouse round.
        anchor: scene point where the mouse is expected (the dense-view scenes centre it at the
            origin); sets the initial depth and the depth prior. null: depth from the mask's size.
    """

    label = "template fitted to silhouette"
    uses_image = True

    def __init__(self, body: Any, source: Optional[Dict[str, Any]] = None, renderer: Optional[Dict[str, Any]] = None,
                 fit_body: Any = "auto", fit_vertices: int = 2000, joints: Sequence[str] = ("spine", "neck", "tail"),
                 axes: Sequence[str] = ("pitch", "yaw"), num_yaws: int = 8, pitches: Sequence[float] = (0.0,),
                 steps: Sequence[int] = (40, 20, 30), resolutions: Sequence[int] = (0, 32, 64),
                 keep: Any = (3, 1), lr: float = 0.03, soft_sigma: float = 0.5, chamfer_weight: float = 0.0,
                 chamfer_points: int = 256, scale_weight: float = 0.01, depth_weight: float = 0.1,
                 rotation_weight: float = 0.1, rotation_scale: float = 0.2, pose_weight: float = 0.01,
                 anchor: Optional[Sequence[float]] = (0.0, 0.0, 0.0)) -> None:
        opts = SilhouetteFitOptions(num_yaws=num_yaws, pitches=list(pitches), steps=list(steps),
                                    resolutions=list(resolutions), keep=keep, lr=lr, soft_sigma=soft_sigma,
                                    chamfer_weight=chamfer_weight, chamfer_points=chamfer_points,
                                    scale_weight=scale_weight, depth_weight=depth_weight,
                                    rotation_weight=rotation_weight, rotation_scale=rotation_scale,
                                    pose_weight=pose_weight, anchor=None if anchor is None else [float(a) for a in anchor])
        body_model = build_from_cfg("body", body)
        src = dict(source or {"name": "mesh_body"})
        self.source = build_from_cfg("scene_source", src, body=body_model, poses=body_model.rest_params(1),
                                     renderer=build_from_cfg("renderer", renderer or {"name": "mesh"}))
        fit_cfg = self._fit_body_cfg(body, fit_body, fit_vertices)
        proxy = body_model if fit_cfg is None else build_from_cfg("body", fit_cfg)
        self.posed = PosedTemplate(proxy, body_model, self.source.center, self.source.mm_to_unit)
        self.full = PosedTemplate(body_model, body_model, self.source.center, self.source.mm_to_unit)
        self.angles = JointAngles(body_model, list(joints), list(axes))
        self.fitter = SilhouetteFitter(self.posed, self.angles, opts)
        self.last_fit: Optional[FitResult] = None

    @staticmethod
    def _fit_body_cfg(body: Any, fit_body: Any, fit_vertices: int) -> Optional[Dict[str, Any]]:
        """The fitting body's config, or None for the dataset's body itself."""
        from ..utils.config import plain_dict

        if fit_body is None:
            return None
        if fit_body != "auto":
            return plain_dict(fit_body) if not isinstance(fit_body, str) else {"name": fit_body}
        cfg = plain_dict(body) if not isinstance(body, str) else {"name": body}
        if cfg.get("name") != "procedural":
            return None
        if int(fit_vertices) < 100:
            raise ConfigError(f"silhouette_fit: fit_vertices must be >= 100, got {fit_vertices}")
        return {**cfg, "target_vertices": int(fit_vertices), "texture_size": 16}

    def _check(self, input_mask: Tensor, input_camera: Optional[Cameras]) -> Tensor:
        return input_view_mask("silhouette_fit", "fit the template to the mask in that camera", input_mask,
                               input_camera)

    def _render(self, vertices: Tensor, cameras: Cameras) -> Dict[str, Tensor]:
        """(V,3) scene vertices -> {rgb, mask, embedding} (N,H,W,C) as ``mesh_body.render_scene`` renders."""
        s, body = self.source, self.source.body
        out = s.renderer(vertices, body.faces, cameras, uvs=body.uvs, uv_faces=body.uv_faces, texture=body.texture,
                         attributes={"embedding": s.embedding_colors}, background=s.background)
        alpha = out["alpha"].float()
        emb = out["embedding"].float() + (1 - alpha) * s.background.view(1, 1, 1, 3)
        return {"rgb": out["rgb"].float(), "mask": alpha, "embedding": emb}

    @torch.no_grad()
    def predict(self, input_rgb: Tensor, input_mask: Tensor, cameras: Cameras,
                input_camera: Optional[Cameras] = None) -> Dict[str, Tensor]:
        """Returns ``rgb`` (V,H,W,3), ``mask`` (V,H,W,1), ``embedding`` (V,H,W,3), the fitted ``mesh``
        ``{vertices (N,3), faces (F,3)}`` (scene frame) and ``fit_iou`` () — the fit's IoU in the
        input view. An empty mask (no pixel > 0.5) has nothing to fit: empty renders (background
        colour, mask 0), no mesh vertices and ``fit_iou`` NaN."""
        mask = self._check(input_mask, input_camera)
        cam = input_camera.to("cpu")
        cams = cameras.to("cpu")
        if not bool((mask > 0.5).any()):
            self.last_fit = None
            bg = self.source.background.view(1, 1, 1, 3).expand(len(cams), cams.height, cams.width, 3).clone()
            return {"rgb": bg, "mask": bg.new_zeros(len(cams), cams.height, cams.width, 1), "embedding": bg.clone(),
                    "mesh": {"vertices": torch.zeros(0, 3), "faces": torch.zeros(0, 3, dtype=torch.long)},
                    "fit_iou": torch.tensor(float("nan"))}
        best = self.fitter.fit(mask, cam)
        theta = self.angles.theta(best["u"][None])
        verts = place(self.full.vertices(theta), best["rotation"][None], best["translation"][None],
                      best["scale"].log().reshape(1, 1))[0]
        sil = self.fitter.renderer(verts, self.full.body.faces, cam)["mask"][0, ..., 0] > 0.5
        fg = mask > 0.5
        iou = float((sil & fg).sum()) / max(float((sil | fg).sum()), 1.0)
        self.last_fit = FitResult(best["rotation"], best["translation"], best["scale"],
                                  self.angles.angles(best["u"][None])[0], theta[0], best["loss"], iou, best["init"])
        out = self._render(verts, cams)
        return {**out, "mesh": {"vertices": verts, "faces": self.full.body.faces.clone()},
                "fit_iou": torch.tensor(iou)}


__all__ = ["FitResult", "SilhouetteFitBaseline", "SilhouetteFitter"]
