"""Embedding objectives (registry kind ``embedding_loss``): L_geo = Σ_ij (‖E_i − E_j‖ − G_V(i,j))².

* ``stress``: the full-matrix objective, minimised by SMACOF (Guttman transform streamed over row
  blocks): every step is O(V²) but monotone, needs no learning rate and no pair sampling.
* ``sampled_stress``: the same objective estimated on random pairs and minimised by Adam; also a
  differentiable torch loss (:meth:`SampledStress.loss`) for use inside other training code.

Both expose ``refine(E, G) -> (E', history)`` where history lists the normalized stress.
"""

from __future__ import annotations

import logging
from typing import List, Tuple

import numpy as np
import torch

from ..errors import ConfigError
from ..registry import register
from .mds import as_tensor32, guttman_step, pair_stats

log = logging.getLogger(__name__)


@register("embedding_loss", "stress")
class FullStress:
    """Full-matrix stress over all vertex pairs, refined by SMACOF (monotone, no step size)."""

    def __init__(self, iterations: int = 20, tol: float = 1e-4, block: int = 1024):
        if iterations < 0:
            raise ConfigError(f"iterations must be >= 0, got {iterations}")
        self.iterations, self.tol, self.block = int(iterations), float(tol), int(block)

    def refine(self, E, G) -> Tuple[np.ndarray, List[float]]:
        """Args: E (V,D) start, G (V,V) float32. Returns E (V,D) float64 and the normalized stress
        before each step and after the last (len = steps + 1)."""
        X = torch.as_tensor(np.asarray(E, dtype=np.float32))
        Gt = as_tensor32(G)
        sgg = sum(float(torch.dot(Gt[i:i + self.block].reshape(-1), Gt[i:i + self.block].reshape(-1)))
                  for i in range(0, len(Gt), self.block))
        history: List[float] = []
        for it in range(self.iterations + 1):
            last = it == self.iterations
            Xn, srr = guttman_step(X, Gt, self.block, update=not last)  # stress of X (+ next iterate)
            history.append(float(np.sqrt(srr / sgg)))
            log.debug("smacof %d: normalized stress %.5f", it, history[-1])
            converged = it > 0 and history[-2] - history[-1] <= self.tol * history[-2]
            if last or converged:
                break  # X (whose stress was just measured) is the result
            X = Xn
        return X.double().numpy(), history


@register("embedding_loss", "sampled_stress")
class SampledStress:
    """Stress estimated on random vertex pairs, refined by Adam (cheap per step, noisy)."""

    def __init__(self, iterations: int = 1000, pairs: int = 16384, lr: float = 0.01, seed: int = 0,
                 eval_every: int = 500, block: int = 1024):
        if iterations < 0 or pairs < 1:
            raise ConfigError(f"need iterations >= 0 and pairs >= 1, got {iterations}, {pairs}")
        self.iterations, self.pairs, self.lr, self.seed = int(iterations), int(pairs), float(lr), int(seed)
        self.eval_every, self.block = max(1, int(eval_every)), int(block)

    @staticmethod
    def loss(E: torch.Tensor, G, i: torch.Tensor, j: torch.Tensor, scale: float = 1.0) -> torch.Tensor:
        """Mean squared stress on pairs (i, j): E (V,D) differentiable, G (V,V), i/j (P,) long,
        G divided by ``scale`` -> scalar."""
        g = as_tensor32(G)[i, j].to(E) / scale
        d = (E[i] - E[j]).pow(2).sum(-1).clamp_min(1e-12).sqrt()  # clamp: finite grad at i == j
        return (d - g).pow(2).mean()

    def refine(self, E, G) -> Tuple[np.ndarray, List[float]]:
        """Args: E (V,D) start, G (V,V) float32. Returns E (V,D) float64 and the full normalized
        stress at the start, every ``eval_every`` steps and at the end."""
        n = len(E)
        Gt = as_tensor32(G)
        # Work in units of the mean geodesic so one learning rate suits any mesh scale.
        scale = float(Gt[:: max(1, n // 256)].mean()) or 1.0
        X = torch.tensor(np.asarray(E, dtype=np.float32) / scale, requires_grad=True)
        opt = torch.optim.Adam([X], lr=self.lr)
        gen = torch.Generator().manual_seed(self.seed)
        history = [pair_stats(X.detach() * scale, G, self.block).normalized_stress]
        for it in range(1, self.iterations + 1):
            i = torch.randint(0, n, (self.pairs,), generator=gen)
            j = torch.randint(0, n, (self.pairs,), generator=gen)
            opt.zero_grad(set_to_none=True)
            loss = self.loss(X, Gt, i, j, scale)
            loss.backward()
            opt.step()
            if it % self.eval_every == 0 or it == self.iterations:
                history.append(pair_stats(X.detach() * scale, G, self.block).normalized_stress)
        return (X.detach() * scale).double().numpy(), history
