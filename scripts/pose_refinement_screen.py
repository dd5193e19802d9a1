"""Screen: does fitting the estimate to the input silhouette (SPIN-style) improve it? (issue #20 §2)

    python scripts/pose_refinement_screen.py [--every 8] [--steps 80] [--w-coeffs 0.002] [--w-rotation 0.05]

Starting from the released estimator's θ coefficients and viewpoint on the held-out eval4 views (every
k-th frame), Adam moves the θ-basis coefficients, a body rotation Q, a translation and a log-scale so
that the posed body's soft silhouette in the estimated input camera matches the input mask (priors keep
the coefficients near the regression and Q near I); refined viewpoint = R_est · Q. Prints the
estimator's and the refined figures and refined − estimator with 95 % intervals over frames; the JSON
summary is the last line. Result (2026-12-24, docs/results.md): no significant gain, so the package
does not refine.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Dict

import torch
from torch import Tensor

from moremouse.cameras import Cameras
from moremouse.geometry.rotations import axis_angle_to_matrix


@dataclass
class RefineOptions:
    """``steps`` Adam steps at learning rate ``lr``; prior weights ``w_coeffs`` (squared distance of
    the θ coefficients from the regression, unit-variance basis), ``w_rotation`` (squared angle of Q,
    rad²), ``w_scale`` (log-scale²); ``fit_vertices``: size of the procedural proxy mesh that is
    rendered (the keypoints come from the full body)."""

    steps: int = 40
    lr: float = 0.03
    w_coeffs: float = 0.02
    w_rotation: float = 0.2
    w_scale: float = 0.1
    soft_sigma: float = 0.5
    fit_vertices: int = 2000


class PoseRefiner:
    def __init__(self, net: Any, body: Any, body_cfg: Dict[str, Any], center: str, mm_to_unit: float,
                 opts: RefineOptions = RefineOptions()) -> None:
        from moremouse.baselines.silhouette_fit_core import PosedTemplate
        from moremouse.registry import build_from_cfg
        from moremouse.render.mesh import MeshRenderer

        self.net, self.body, self.opts = net, body, opts
        proxy = body
        if (body_cfg or {}).get("name") == "procedural":
            proxy = build_from_cfg("body", {**body_cfg, "target_vertices": int(opts.fit_vertices), "texture_size": 16})
        self.posed = PosedTemplate(proxy, body, center, mm_to_unit)
        self.renderer = MeshRenderer(soft_silhouette=True, soft_sigma=opts.soft_sigma, background=0.0)

    def refine(self, mask: Tensor, cam: Cameras, coeffs: Tensor) -> Dict[str, Tensor]:
        """``mask`` (S,S) in [0,1], ``cam`` the estimated input camera (1 view, S×S), ``coeffs`` (k,) ->
        ``{coeffs, Q (3,3), theta (J,3), loss}``."""
        o = self.opts
        c0 = coeffs.detach().float()
        p = {"c": c0.clone(), "w": torch.zeros(3), "t": torch.zeros(3), "s": torch.zeros(1)}
        for v in p.values():
            v.requires_grad_(True)
        opt = torch.optim.Adam([{"params": [p["c"]], "lr": 3 * o.lr}, {"params": [p["w"], p["s"]], "lr": o.lr},
                                {"params": [p["t"]], "lr": o.lr / 3}])
        target = mask.float()
        faces = self.posed.body.faces
        loss = torch.zeros(())
        with torch.enable_grad():
            for _ in range(int(o.steps)):
                theta = self.net.theta_from_coeffs(p["c"][None])
                X = self.posed.vertices(theta)[0]
                Q = axis_angle_to_matrix(p["w"])
                X = torch.exp(p["s"]) * X @ Q.T + p["t"]
                alpha = self.renderer(X, faces, cam)["alpha"][0, ..., 0]
                loss = ((alpha - target) ** 2).sum() / target.sum().clamp_min(1.0)
                loss = loss + o.w_coeffs * ((p["c"] - c0) ** 2).sum() + o.w_rotation * (p["w"] ** 2).sum() \
                    + o.w_scale * (p["s"] ** 2).sum()
                opt.zero_grad()
                loss.backward()
                opt.step()
        with torch.no_grad():
            return {"coeffs": p["c"].detach(), "Q": axis_angle_to_matrix(p["w"].detach()),
                    "theta": self.net.theta_from_coeffs(p["c"].detach()[None])[0], "loss": loss.detach()}




def main(argv=None) -> int:
    import argparse
    import json
    import time

    import numpy as np

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--every", type=int, default=8)
    ap.add_argument("--steps", type=int, default=80)
    ap.add_argument("--w-coeffs", type=float, default=0.002)
    ap.add_argument("--w-rotation", type=float, default=0.05)
    args = ap.parse_args(argv)
    from moremouse.pose.checkpoint import load_pose_estimator, default_pose_checkpoint
    from moremouse.pose.bank import BankSpec, load_or_build_bank
    from moremouse.pose.train import bank_tensors, score

    from moremouse.pose.estimator import posed_body
    from moremouse.evaluation.pose_eval import method_scores, summarise, compare
    from moremouse.cameras import Cameras
    est=load_pose_estimator(default_pose_checkpoint())
    hp=est.hyper_parameters; d=hp["data"]
    bank=load_or_build_bank(d["generation"], hp["body"], d["pose_prior"], BankSpec(split="eval", max_frames=48, views=["front","back","left","right"], seed=1), progress=False, cameras=True)
    t=bank_tensors(bank)
    rows=np.nonzero(np.isin(bank["view_frame"], np.arange(0,48,int(str(args.every)))))[0]
    opts=RefineOptions(steps=args.steps, w_coeffs=args.w_coeffs, w_rotation=args.w_rotation)
    ref=PoseRefiner(est.net, est.body, hp["body"], est.center, est.mm_to_unit, opts)
    s=score(est.net, est.body, t, est.center, est.mm_to_unit)
    Rr, kr = [], []
    t0=time.time()
    for i in rows:
        rgb=t["rgb"][i:i+1].float()/255; m=t["mask"][i:i+1].float()[...,None]/255
        out=est.net(est.net.network_input(rgb, m)); e=est.net.decode(out)
        cam=Cameras(torch.from_numpy(bank["K_pre"][i])[None], e.R.detach(), torch.tensor([[0,0,2.22]]), 64, 64, None, ["in"])
        r=ref.refine(m[0,...,0], cam, out["theta_coeffs"][0].detach())
        Rr.append(e.R[0].detach() @ r["Q"])
        kr.append(posed_body(est.body, r["theta"][None], out["bone_lengths"].detach(), est.center, est.mm_to_unit)["keypoints"][0].detach())
    print("sec/input", (time.time()-t0)/len(rows))
    sub={k:v[rows] for k,v in t.items()}
    a=method_scores(s["R_pred"][rows], s["keypoints_pred"][rows], sub["R"], sub["keypoints"], 180.)
    b=method_scores(torch.stack(Rr), torch.stack(kr), sub["R"], sub["keypoints"], 180.)
    for n,x in (("est",a),("refined",b)):
        sm=summarise(x); print(n, round(sm["median_angle_deg"],2), {k: round(v,2) for k,v in sm["mpjpe_raw_mm"].items()}, round(sm["mpjpe_pa_mm"]["all"],2))
    c=compare(b,a,bank["frames"][bank["view_frame"]][rows]); print({k:(round(v["mean_diff"],2),[round(z,2) for z in v["ci95"]]) for k,v in c.items()})
    print(json.dumps({"refined_minus_estimator": {k: v["mean_diff"] for k, v in c.items()}}))
    return 0


if __name__ == "__main__":
    import sys

    sys.exit(main())
