"""Model-internal diagnostics of a MoReMouse checkpoint: gradient / weight norms per module on a
training batch, cross-attention statistics per decoder block, and a linear viewpoint probe of the
encoder's pooled token. CPU, deterministic (seeded ray sampling, fixed sample choice)."""

from __future__ import annotations

import math
import re
import warnings
from typing import Any, Dict, List, Mapping, Optional, Sequence, Tuple

import torch
from torch import Tensor, nn

from ..data.dataset import DenseViewDataset, collate_scenes
from .controls import ControlInput
from .diagnostics_inputs import relative_change

#: parameter groups of :func:`gradient_norms`: name -> regex over ``MoReMouseNet`` parameter names
#: (vit_tiny and the transformers DINOv2 layout); parameters matching none go to ``other``.
MODULE_GROUPS = (
    ("encoder_patch_embedding", r"^encoder\.(patch|cls|pos)\b|^encoder\.model\.embeddings\."),
    ("encoder_blocks", r"^encoder\.(blocks|norm)\.|^encoder\.model\.(encoder|layernorm)\."),
    ("decoder_queries", r"^decoder\.tokens$"),
    ("decoder_cross_attention", r"^decoder\.blocks\.\d+\.(cross_attn|norm2)\."),
    ("decoder_self_attention", r"^decoder\.blocks\.\d+\.(self_attn|norm1)\."),
    ("decoder_mlp", r"^decoder\.blocks\.\d+\.(mlp|norm3)\."),
    ("upsampler", r"^decoder\.(upsampler|norm)\."),
    ("lifter", r"^lifter\."),
    ("camera_token", r"^camera_token\."),
    ("field_trunk", r"^field\.trunk\."),
    ("field_heads", r"^field\.heads\."),
)


def group_parameters(net: nn.Module) -> Dict[str, List[Tuple[str, nn.Parameter]]]:
    """``{group: [(name, parameter)]}`` by :data:`MODULE_GROUPS` (first match wins); groups with
    no parameters (e.g. ``lifter`` of a model without one) are left out."""
    out: Dict[str, List[Tuple[str, nn.Parameter]]] = {}
    for name, p in net.named_parameters():
        group = next((g for g, rx in MODULE_GROUPS if re.search(rx, name)), "other")
        out.setdefault(group, []).append((name, p))
    return out


def _norm(tensors: Sequence[Optional[Tensor]]) -> float:
    return math.sqrt(sum(float(t.detach().double().pow(2).sum()) for t in tensors if t is not None))


def build_system(ckpt: Mapping[str, Any], source: Any = "checkpoint") -> nn.Module:
    """The checkpoint's :class:`~moremouse.systems.MoReMouseSystem` rebuilt from its own
    hyper-parameters (model, loss, optim, fg_ray_fraction) with its weights loaded."""
    from ..baselines.moremouse_method import offline_model_config
    from ..registry import build
    from ..utils.checkpoint import load_state_dict_checked

    hp = ckpt["hyper_parameters"]
    net_state = {k[len("net."):]: v for k, v in ckpt["state_dict"].items() if k.startswith("net.")}
    model = offline_model_config(hp["model"], net_state)  # no DINOv2 files needed: the checkpoint has the weights
    system = build("system", "moremouse", model=model, loss=hp["loss"], optim=hp["optim"],
                   fg_ray_fraction=float(hp.get("fg_ray_fraction", 0.5)))
    load_state_dict_checked(system, ckpt["state_dict"], source, "training system")
    return system


def gradient_norms(ckpt: Mapping[str, Any], train_ds: DenseViewDataset, batch_size: int = 2,
                   seed: int = 0) -> Dict[str, Any]:
    """Gradient norm / weight norm per module group for one training batch and the checkpoint's
    own loss (its ``training_step``, training mode, ray sampling seeded with ``seed``).

    The batch is the first ``batch_size`` samples of ``train_ds`` (deterministic view choice).
    Returns ``{"available": True, "loss", "batch_size", "groups": {group: {"grad_norm",
    "weight_norm", "ratio" (grad / weight), "num_parameters"}}}``; parameters without a gradient
    count as zero. ``{"available": False, "reason"}`` when the objective cannot be built here
    (an LPIPS term of weight > 0 whose trunk is absent).
    """
    try:
        system = build_system(ckpt)
    except FileNotFoundError as exc:  # LpipsUnavailable is one
        return {"available": False, "reason": f"{type(exc).__name__}: {exc}"}
    system.train()
    batch = collate_scenes([train_ds[i] for i in range(min(int(batch_size), len(train_ds)))])
    torch.manual_seed(seed)
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*self.log.*")  # no Trainer attached: logging is a no-op
        loss = system.training_step(batch, 0)
    system.zero_grad(set_to_none=True)
    loss.backward()
    groups = {}
    for group, params in group_parameters(system.net).items():
        g, w = _norm([p.grad for _, p in params]), _norm([p for _, p in params])
        groups[group] = {"grad_norm": g, "weight_norm": w, "ratio": g / w if w > 0 else None,
                         "num_parameters": sum(p.numel() for _, p in params)}
    return {"available": True, "loss": float(loss.detach()), "batch_size": int(batch["input_rgb"].shape[0]),
            "groups": groups}


class CrossAttentionRecorder:
    """Forward hooks on every decoder block with cross-attention: the residual stream entering the
    cross-attention (input of the block's ``norm2``, which only feeds it) and the cross-attention
    output, both detached, of the latest forward pass. Use as a context manager."""

    def __init__(self, decoder: nn.Module):
        self.blocks = [(i, b) for i, b in enumerate(getattr(decoder, "blocks", []))
                       if getattr(b, "cross_attn", None) is not None and hasattr(b, "norm2")]
        self.residual: Dict[int, Tensor] = {}
        self.output: Dict[int, Tensor] = {}
        self._handles: List[Any] = []

    def __enter__(self) -> "CrossAttentionRecorder":
        for i, blk in self.blocks:
            self._handles.append(blk.norm2.register_forward_hook(self._keep(self.residual, i, from_input=True)))
            self._handles.append(blk.cross_attn.register_forward_hook(self._keep(self.output, i, from_input=False)))
        return self

    def __exit__(self, *exc) -> None:
        for h in self._handles:
            h.remove()
        self._handles = []

    @staticmethod
    def _keep(store: Dict[int, Tensor], i: int, from_input: bool):
        def hook(module, inputs, output):
            store[i] = (inputs[0] if from_input else output).detach().clone()
        return hook

    def snapshot(self) -> Tuple[Dict[int, Tensor], Dict[int, Tensor]]:
        return dict(self.residual), dict(self.output)


@torch.no_grad()
def cross_attention_stats(net: nn.Module, inputs: Sequence[Mapping[str, ControlInput]]) -> Dict[str, Any]:
    """Per decoder block: ``output_over_residual`` = ||cross-attention output|| / ||residual stream
    entering it|| (real input), ``real_vs_blank`` = ||out_real − out_blank|| / ||out_real|| and
    ``residual_real_vs_blank`` (the same for the residual stream), each the mean over scenes.

    ``inputs``: per scene ``{"real": ControlInput, "blank": ControlInput}``. Returns
    ``{"available": True, "n_scenes", "blocks": [{"block", ...}]}`` or ``{"available": False,
    "reason"}`` for a decoder without cross-attention blocks.
    """
    net.eval()
    rec = CrossAttentionRecorder(net.decoder)
    if not rec.blocks:
        return {"available": False, "reason": "the decoder has no cross-attention blocks"}
    acc: Dict[int, Dict[str, List[float]]] = {i: {"output_over_residual": [], "real_vs_blank": [],
                                                  "residual_real_vs_blank": []} for i, _ in rec.blocks}
    with rec:
        for scene in inputs:
            runs = {}
            for name in ("real", "blank"):
                cam = scene[name].camera
                net.encode(scene[name].rgb[None], cam.K, cam.t, cam.R)
                runs[name] = rec.snapshot()
            (res_r, out_r), (res_b, out_b) = runs["real"], runs["blank"]
            for i, vals in acc.items():
                den = float(res_r[i].double().norm())
                vals["output_over_residual"].append(float(out_r[i].double().norm()) / den if den > 0 else math.inf)
                vals["real_vs_blank"].append(relative_change(out_r[i], out_b[i]))
                vals["residual_real_vs_blank"].append(relative_change(res_r[i], res_b[i]))
    blocks = [{"block": i, **{k: sum(v) / len(v) for k, v in vals.items()}} for i, vals in acc.items()]
    return {"available": True, "n_scenes": len(inputs), "blocks": blocks}


# -- linear viewpoint probe ------------------------------------------------------------------------

def ridge_fit(X: Tensor, Y: Tensor, alpha: float = 1.0) -> Dict[str, Tensor]:
    """Closed-form ridge regression on standardised features: minimises ||Z W − (Y − ȳ)||² + α||W||²
    with ``Z = (X − μ) / σ`` (constant features get σ = 1). X (N,D), Y (N,K) -> the model dict
    ``{W (D,K), mean, std, y_mean}`` for :func:`ridge_predict` (float64)."""
    X, Y = X.double(), Y.double()
    mu, sd = X.mean(0), X.std(0, unbiased=False)
    sd = torch.where(sd > 1e-12, sd, torch.ones_like(sd))
    Z, y_mean = (X - mu) / sd, Y.mean(0)
    n, d = Z.shape
    eye = torch.eye(min(n, d), dtype=Z.dtype)
    if d <= n:
        W = torch.linalg.solve(Z.T @ Z + alpha * eye, Z.T @ (Y - y_mean))
    else:  # dual form: D > N
        W = Z.T @ torch.linalg.solve(Z @ Z.T + alpha * eye, Y - y_mean)
    return {"W": W, "mean": mu, "std": sd, "y_mean": y_mean}


def ridge_predict(model: Mapping[str, Tensor], X: Tensor) -> Tensor:
    """(N,D) features -> (N,K) predictions of a :func:`ridge_fit` model."""
    return (X.double() - model["mean"]) / model["std"] @ model["W"] + model["y_mean"]


def r2_scores(Y: Tensor, Y_hat: Tensor, eps: float = 1e-10) -> List[Optional[float]]:
    """Coefficient of determination per column, 1 − SS_res / SS_tot (None where the column is
    constant: R² is undefined there)."""
    Y, Y_hat = Y.double(), Y_hat.double()
    ss_tot = ((Y - Y.mean(0)) ** 2).sum(0)
    ss_res = ((Y - Y_hat) ** 2).sum(0)
    return [None if float(t) <= eps * len(Y) else 1.0 - float(r) / float(t) for r, t in zip(ss_res, ss_tot)]


def choose_alpha(X: Tensor, Y: Tensor, alphas: Sequence[float] = (1e-2, 1e-1, 1.0, 10.0, 100.0, 1000.0),
                 folds: int = 5) -> float:
    """The ridge strength of ``alphas`` with the smallest mean squared error over ``folds``
    contiguous cross-validation folds of (X, Y) (deterministic); the middle value when N < folds."""
    n = X.shape[0]
    if n < max(folds, 2):
        return float(alphas[len(alphas) // 2])
    bounds = [round(f * n / folds) for f in range(folds + 1)]
    best, best_err = float(alphas[0]), math.inf
    for a in alphas:
        err = 0.0
        for lo, hi in zip(bounds, bounds[1:]):
            test = torch.zeros(n, dtype=torch.bool)
            test[lo:hi] = True
            model = ridge_fit(X[~test], Y[~test], a)
            err += float(((ridge_predict(model, X[test]) - Y[test].double()) ** 2).sum())
        if err < best_err:
            best, best_err = float(a), err
    return best


def viewpoint_targets(centers: Tensor) -> Tensor:
    """(N,3) camera centres (world, z up) -> (N,3) ``(cos az, sin az, elevation)`` of the centre
    direction, azimuth about +z from +x, elevation in radians."""
    d = centers.double() / centers.double().norm(dim=-1, keepdim=True).clamp_min(1e-12)
    az = torch.atan2(d[:, 1], d[:, 0])
    return torch.stack([az.cos(), az.sin(), d[:, 2].clamp(-1, 1).asin()], -1)


PROBE_TARGETS = ("cos_az", "sin_az", "elevation")


def probe_inputs(ds: DenseViewDataset, n: int, seed: int = 0, skip: int = 0) -> Tuple[Tensor, Tensor]:
    """``n`` preprocessed inputs drawn (seeded, without replacement) from every (scene, view) of
    ``ds`` -> images (n,H,W,3) and their cameras' centres (n,3) in the world frame. ``skip``
    passes over the first draws (a disjoint set for the same seed); fewer when ``ds`` runs out."""
    from ..cameras import Cameras

    pairs = [(scene, v) for scene in ds.indices for v in range(ds.num_views)]
    order = torch.randperm(len(pairs), generator=torch.Generator().manual_seed(seed))
    order = order[int(skip): int(skip) + int(n)].tolist()
    images, centers = [], []
    for j in order:
        scene, view = pairs[j]
        images.append(ds.input_view(scene, view)["input_rgb"])
        centers.append(Cameras.from_dict(ds.reader.meta(scene)["cameras"]).centers[view])
    return torch.stack(images), torch.stack(centers)


@torch.no_grad()
def pooled_tokens(net: nn.Module, images: Tensor, chunk: int = 32) -> Tensor:
    """(N,H,W,3) -> (N,C): the encoder's patch tokens (the row-major grid that ends its sequence)
    averaged over the grid."""
    net.eval()
    gh, gw = net.encoder.grid_size
    return torch.cat([net.encoder(x)[:, -gh * gw:].mean(1) for x in images.split(chunk)])


def viewpoint_probe(net: nn.Module, train_ds: DenseViewDataset, heldout_ds: DenseViewDataset,
                    n_train: int = 200, n_heldout: int = 200, seed: int = 0) -> Dict[str, Any]:
    """Does the encoder's mean-pooled token carry the input viewpoint?

    Ridge regression (closed form, α by 5-fold cross-validation on the training inputs) from the
    pooled tokens of ``n_train`` TRAIN-split inputs to ``(cos az, sin az, elevation)`` of the input
    camera centre's direction, scored on ``n_heldout`` inputs of ``heldout_ds`` (the eval split)
    and on up to ``n_heldout`` other TRAIN-split inputs (disjoint (scene, view) draws; the eval
    rig's views are all horizontal, so only these score the elevation).

    Returns ``{"targets", "alpha", "n_train", "n_heldout", "n_train_heldout", "r2_train" (in
    sample), "r2_heldout", "rmse_heldout", "heldout_target_std", "r2_train_heldout"}``, each
    ``r2_*`` / ``rmse`` / std per target; R² is None for a target constant on that set (or an
    empty set).
    """
    x_img, c_tr = probe_inputs(train_ds, n_train, seed)
    Xtr, Ytr = pooled_tokens(net, x_img), viewpoint_targets(c_tr)
    alpha = choose_alpha(Xtr, Ytr)
    model = ridge_fit(Xtr, Ytr, alpha)
    x_img, c_te = probe_inputs(heldout_ds, n_heldout, seed)
    Xte, Yte = pooled_tokens(net, x_img), viewpoint_targets(c_te)
    pred = ridge_predict(model, Xte)
    x_img, c_tt = None, None
    if len(Xtr) < _num_pairs(train_ds):  # train inputs the probe was not fitted on
        x_img, c_tt = probe_inputs(train_ds, n_heldout, seed, skip=len(Xtr))

    def per_target(values):
        return dict(zip(PROBE_TARGETS, values))

    out = {"targets": list(PROBE_TARGETS), "alpha": alpha, "n_train": len(Xtr), "n_heldout": len(Xte),
           "n_train_heldout": 0 if x_img is None else len(x_img),
           "r2_train": per_target(r2_scores(Ytr, ridge_predict(model, Xtr))),
           "r2_heldout": per_target(r2_scores(Yte, pred)),
           "rmse_heldout": per_target(((pred - Yte) ** 2).mean(0).sqrt().tolist()),
           "heldout_target_std": per_target(Yte.std(0, unbiased=False).tolist()),
           "r2_train_heldout": per_target([None] * len(PROBE_TARGETS))}
    if x_img is not None:
        Ytt = viewpoint_targets(c_tt)
        out["r2_train_heldout"] = per_target(r2_scores(Ytt, ridge_predict(model, pooled_tokens(net, x_img))))
    return out


def _num_pairs(ds: DenseViewDataset) -> int:
    return len(ds.indices) * ds.num_views
