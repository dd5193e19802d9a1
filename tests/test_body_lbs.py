import math

import torch

from moremouse.body.lbs import forward_kinematics, lbs, rigid_inverse, tree_levels
from moremouse.geometry.rotations import axis_angle_to_matrix


def test_three_joint_chain_by_hand():
    # chain 0 -> 1 -> 2, bones of length 1 along +x; rotate joint 1 by 90° about z
    parents = torch.tensor([-1, 0, 1])
    offsets = torch.tensor([[[0.0, 0, 0], [1, 0, 0], [1, 0, 0]]])
    rot = torch.zeros(1, 3, 3)
    rot[0, 1, 2] = math.pi / 2
    G = forward_kinematics(axis_angle_to_matrix(rot), offsets, parents)
    assert torch.allclose(G[0, :, :3, 3], torch.tensor([[0.0, 0, 0], [1, 0, 0], [1, 1, 0]]), atol=1e-6)
    # LBS: a vertex at (1.5,0,0) fully on joint 1 rotates about joint 1 to (1,0.5,0)
    G_rest = forward_kinematics(torch.eye(3).expand(1, 3, 3, 3), offsets, parents)[0]
    W = torch.tensor([[0.0, 1.0, 0.0], [0.5, 0.5, 0.0]])
    V = torch.tensor([[1.5, 0.0, 0.0], [1.0, 1.0, 0.0]])
    verts, joints, A, _ = lbs(axis_angle_to_matrix(rot), offsets, parents, rigid_inverse(G_rest), V, W)
    assert torch.allclose(verts[0, 0], torch.tensor([1.0, 0.5, 0.0]), atol=1e-6)
    # blend of identity (joint 0) and rotation about (1,0,0): (1,1,0) -> 0.5*(1,1,0) + 0.5*(0,0,0)
    assert torch.allclose(verts[0, 1], torch.tensor([0.5, 0.5, 0.0]), atol=1e-6)
    sparse = lbs(axis_angle_to_matrix(rot), offsets, parents, rigid_inverse(G_rest), V, W.to_sparse())[0]
    assert torch.allclose(sparse, verts)


def test_tree_levels_and_bad_order():
    lv = tree_levels([-1, 0, 0, 1, 3])
    assert [x.tolist() for x in lv] == [[0], [1, 2], [3], [4]]
    import pytest

    with pytest.raises(ValueError, match="parents"):
        tree_levels([-1, 2, 0])


def test_gradients_reach_rotations_and_offsets():
    parents = torch.tensor([-1, 0, 1, 1])
    rot = (0.3 * torch.randn(4, 4, 3)).requires_grad_()
    off = torch.randn(4, 4, 3).requires_grad_()
    G = forward_kinematics(axis_angle_to_matrix(rot), off, parents)
    G[:, -1, :3, 3].pow(2).sum().backward()
    assert rot.grad[:, :2].abs().sum() > 0 and off.grad.abs().sum() > 0
