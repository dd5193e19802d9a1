"""Forward kinematics over a joint tree and linear blend skinning (pure torch; the rotation
conversions they are used with live in :mod:`moremouse.geometry.rotations`).

Conventions (column vectors): a joint's local transform is ``L_j = [R_j | t_j]`` where ``t_j`` is
the joint's offset from its parent expressed in the parent's frame; world transforms chain as
``G_j = G_parent(j) · L_j``; skinning transforms are ``A_j = G_j · G_rest,j⁻¹`` and a vertex is
``v' = Σ_j w_vj · A_j · v``. Everything is batched and works on any device.
"""

from __future__ import annotations

from typing import List, Optional, Sequence, Union

import torch
from torch import Tensor


def make_transform(R: Tensor, t: Tensor) -> Tensor:
    """(...,3,3) linear part + (...,3) translation -> (...,4,4) homogeneous transforms."""
    top = torch.cat([R, t.unsqueeze(-1)], dim=-1)
    bottom = torch.zeros(*R.shape[:-2], 1, 4, dtype=R.dtype, device=R.device)
    bottom[..., 0, 3] = 1.0
    return torch.cat([top, bottom], dim=-2)


def rigid_inverse(G: Tensor) -> Tensor:
    """Inverse of (...,4,4) rigid transforms [R|t] -> [Rᵀ | -Rᵀt]."""
    Rt = G[..., :3, :3].transpose(-1, -2)
    return make_transform(Rt, -(Rt @ G[..., :3, 3:]).squeeze(-1))


def tree_levels(parents: Union[Tensor, Sequence[int]]) -> List[Tensor]:
    """Group joints by depth in the tree; (J,) parents with -1 for roots -> list of index tensors.

    Requires parents[j] < j (topological order), which every model here satisfies.
    """
    par = [int(p) for p in (parents.tolist() if isinstance(parents, Tensor) else parents)]
    depth: List[int] = []
    for j, p in enumerate(par):
        if p >= j:
            raise ValueError(f"joint tree needs parents[j] < j; joint {j} has parent {p}")
        depth.append(0 if p < 0 else depth[p] + 1)
    levels = [[] for _ in range(max(depth) + 1)] if depth else []
    for j, d in enumerate(depth):
        levels[d].append(j)
    return [torch.tensor(lv, dtype=torch.long) for lv in levels]


def forward_kinematics(local_rot: Tensor, offsets: Tensor, parents: Tensor,
                       levels: Optional[List[Tensor]] = None) -> Tensor:
    """World joint transforms from local rotations and parent-frame offsets.

    Args:
        local_rot: (B,J,3,3) local linear parts (rotations, possibly times a scale).
        offsets: (B,J,3) offsets t_j (for roots: the root position).
        parents: (J,) parent indices, -1 for roots, parents[j] < j.
        levels: optional precomputed :func:`tree_levels` (one batched matmul per depth level).
    Returns:
        (B,J,4,4) world transforms G.
    """
    L = make_transform(local_rot, offsets)
    if levels is None:
        levels = tree_levels(parents)
    G = L
    dev = L.device
    par = parents.to(dev)
    for idx in levels[1:]:
        idx = idx.to(dev)
        # out-of-place index_copy keeps autograd simple; levels are few (tree depth), not J
        G = G.index_copy(1, idx, G[:, par[idx]] @ L[:, idx])
    return G


def skinning_transforms(G: Tensor, G_rest_inv: Tensor) -> Tensor:
    """(B,J,4,4) posed world transforms and (J,4,4) inverse rest transforms -> (B,J,4,4) A = G·G_rest⁻¹."""
    return G @ G_rest_inv


def skin_vertices(A: Tensor, rest_vertices: Tensor, weights: Tensor) -> Tensor:
    """Linear blend skinning.

    Args:
        A: (B,J,4,4) skinning transforms.
        rest_vertices: (V,3) rest-pose vertices.
        weights: (V,J) dense or sparse (torch.sparse COO/CSR) skinning weights.
    Returns:
        (B,V,3) skinned vertices.
    """
    B, J = A.shape[:2]
    flat = A[:, :, :3, :].permute(1, 0, 2, 3).reshape(J, B * 12)  # (J, B*12)
    if weights.is_sparse or weights.layout == torch.sparse_csr:
        T = torch.sparse.mm(weights, flat)
    else:
        T = weights @ flat
    T = T.reshape(-1, B, 3, 4).permute(1, 0, 2, 3)  # (B,V,3,4)
    return (T[..., :3] @ rest_vertices.unsqueeze(-1)).squeeze(-1) + T[..., 3]


def lbs(local_rot: Tensor, offsets: Tensor, parents: Tensor, G_rest_inv: Tensor, rest_vertices: Tensor,
        weights: Tensor, levels: Optional[List[Tensor]] = None):
    """FK + LBS in one call.

    Returns:
        vertices (B,V,3), joints (B,J,3), skinning transforms A (B,J,4,4), world transforms G (B,J,4,4).
    """
    G = forward_kinematics(local_rot, offsets, parents, levels)
    A = skinning_transforms(G, G_rest_inv)
    return skin_vertices(A, rest_vertices, weights), G[..., :3, 3], A, G


__all__ = ["make_transform", "rigid_inverse", "tree_levels", "forward_kinematics", "skinning_transforms", "skin_vertices",
           "lbs"]
