"""Metric MDS on a (V,V) distance matrix without full-size temporaries.

* :func:`classical_mds`: top eigenvectors of B = -½ J (G∘G) J (J = centring), found by ARPACK
  (``scipy.sparse.linalg.eigsh``) on a matrix-free operator; each product streams G in row blocks.
* :func:`pair_stats`: stress statistics over all pairs i ≠ j (one block pass); :func:`guttman_step`:
  the SMACOF Guttman transform X⁺ = (1/n) B(X) X (which never increases stress).
"""

from __future__ import annotations

import contextlib
from dataclasses import dataclass
from typing import Iterator, Optional, Tuple

import numpy as np
import torch


def as_tensor32(G) -> torch.Tensor:
    """(V,V) float32 numpy matrix -> torch tensor sharing its memory (no copy)."""
    if isinstance(G, torch.Tensor):
        return G
    if G.dtype != np.float32:
        raise ValueError(f"distance matrix must be float32 (avoids full-size float64 copies), got {G.dtype}")
    return torch.from_numpy(G)


#: Below this many vertices the pair loops run single-threaded: each BLAS call is then tiny and
#: waking the thread pool costs far more than it saves (10-1000x slower on a busy 2-core machine).
SMALL_PROBLEM = 2048


@contextlib.contextmanager
def threads_for(n: int) -> Iterator[None]:
    """Run the enclosed torch work on one thread when ``n`` < :data:`SMALL_PROBLEM`."""
    before = torch.get_num_threads()
    if n >= SMALL_PROBLEM or before == 1:
        yield
        return
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(before)


def classical_mds(G, dim: int = 3, block: int = 1024, seed: int = 0) -> np.ndarray:
    """Classical (Torgerson) MDS.

    Args:
        G: (V,V) float32 distances.
        dim: embedding dimension.
    Returns:
        X: (V,dim) float64, columns ordered by decreasing eigenvalue (negative ones clipped to 0).
    """
    Gt = as_tensor32(G)
    n = Gt.shape[0]
    if n <= dim:
        raise ValueError(f"classical MDS into {dim} dimensions needs more than {dim} points, got {n}")

    def matmat(X: np.ndarray) -> np.ndarray:
        X = np.asarray(X, dtype=np.float64).reshape(n, -1)
        Xc = torch.from_numpy(X - X.mean(0, keepdims=True)).float()
        Y = torch.empty(n, Xc.shape[1], dtype=torch.float64)
        for i0 in range(0, n, block):
            Gb = Gt[i0:i0 + block]
            Y[i0:i0 + block] = ((Gb * Gb) @ Xc).double()
        Y = Y.numpy()
        return -0.5 * (Y - Y.mean(0, keepdims=True))

    from scipy.sparse.linalg import LinearOperator, eigsh  # lazily: registry load stays fast

    op = LinearOperator((n, n), matvec=lambda x: matmat(x)[:, 0], matmat=matmat, dtype=np.float64)
    v0 = np.random.default_rng(seed).standard_normal(n)  # fixed start -> reproducible result
    vals, vecs = eigsh(op, k=dim, which="LA", v0=v0, tol=1e-6)
    order = np.argsort(-vals)
    vals, vecs = vals[order], vecs[:, order]
    return vecs * np.sqrt(np.clip(vals, 0.0, None))[None, :]


@dataclass
class PairStats:
    """Stress statistics over all ordered pairs i ≠ j.

    Attributes:
        raw_stress: Σ (d_E − G)², the objective of the paper (L_geo).
        normalized_stress: sqrt(Σ (d_E − G)² / Σ G²).
        correlation: Pearson correlation between d_E and G over the same pairs.
        num_pairs: V (V − 1).
    """

    raw_stress: float
    normalized_stress: float
    correlation: float
    num_pairs: int


def pair_stats(X, G, block: int = 1024) -> PairStats:
    """Stress statistics of an embedding X (V,D) against distances G (V,V) float32, one block pass."""
    Gt = as_tensor32(G)
    Xt = (X if isinstance(X, torch.Tensor) else torch.from_numpy(np.asarray(X))).detach().float()
    n = Gt.shape[0]
    s = torch.zeros(6, dtype=torch.float64)  # Σd, Σg, Σd², Σg², Σdg, Σ(d-g)²
    for i0 in range(0, n, block):
        i1 = min(i0 + block, n)
        g = Gt[i0:i1]
        # Direct differences (not the matmul form) so near-zero distances stay accurate.
        d = torch.cdist(Xt[i0:i1], Xt, compute_mode="donot_use_mm_for_euclid_dist")
        diag = torch.arange(i1 - i0)
        d[diag, diag + i0] = 0.0  # i == j pairs contribute nothing (g is 0 there too)
        r = d - g
        s += torch.stack([d.sum(), g.sum(), (d * d).sum(), (g * g).sum(), (d * g).sum(), (r * r).sum()]).double()
    m = n * (n - 1)
    sd, sg, sdd, sgg, sdg, srr = s.tolist()
    cov = sdg / m - (sd / m) * (sg / m)
    var_d, var_g = sdd / m - (sd / m) ** 2, sgg / m - (sg / m) ** 2
    corr = cov / np.sqrt(var_d * var_g) if var_d > 0 and var_g > 0 else float("nan")
    return PairStats(raw_stress=srr, normalized_stress=float(np.sqrt(srr / sgg)) if sgg > 0 else float("nan"),
                     correlation=float(corr), num_pairs=m)


def guttman_step(X: torch.Tensor, G, block: int = 1024, update: bool = True) -> Tuple[Optional[torch.Tensor], float]:
    """One SMACOF step (unit weights): X⁺ = (1/V) B(X) X with B_ij = −G_ij / d_ij (i ≠ j).

    Args:
        X: (V,D) float32; G: (V,V) float32.
        update: False = only measure the stress (X⁺ is None).
    Returns:
        (X⁺ (V,D) float32 or None, raw stress Σ_{i≠j} (d_ij − G_ij)² of the input X).
    Kept to few full-size passes per block: this is the inner loop of the refinement.
    """
    Gt = as_tensor32(G)
    n = Gt.shape[0]
    Xn = torch.empty_like(X) if update else None
    # d_ij is clamped below, which keeps ratio·(x_i − x_j) bounded by G_ij for (near-)coincident points.
    eps = 1e-7 * float(Gt[0].max() or 1.0)
    srr = 0.0
    for i0 in range(0, n, block):
        i1 = min(i0 + block, n)
        g = Gt[i0:i1]
        d = torch.cdist(X[i0:i1], X, compute_mode="donot_use_mm_for_euclid_dist")
        r = torch.sub(d, g)
        srr += float(torch.dot(r.view(-1), r.view(-1)))  # the diagonal is 0 − 0 up to rounding
        if not update:
            continue
        ratio = torch.div(g, d.clamp_min_(eps), out=r)  # diagonal: g = 0 -> ratio 0, as B_ii excludes j = i
        Xn[i0:i1] = (ratio.sum(1, keepdim=True) * X[i0:i1] - ratio @ X) / n
    return Xn, srr
