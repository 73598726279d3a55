"""Posing the avatar: static stays, rigid follows the pose, face follows pose and mesh."""

from __future__ import annotations

import torch

from pdgs.groups import FACE, RIGID, STATIC
from pdgs.trainer.avatar import Avatar, quat_multiply, rotmat_to_quat
from pdgs.trainer.render.project import quat_to_rotmat


def test_rotation_quaternion_round_trip_and_product():
    g = torch.Generator().manual_seed(0)
    for _ in range(50):
        q = torch.randn(4, generator=g, dtype=torch.float64)
        r = quat_to_rotmat(q[None])[0]
        torch.testing.assert_close(quat_to_rotmat(rotmat_to_quat(r)[None])[0], r)
        b = torch.randn(4, generator=g, dtype=torch.float64)
        product = quat_to_rotmat(quat_multiply(q, b)[None])[0]
        torch.testing.assert_close(product, r @ quat_to_rotmat(b[None])[0])


def test_posed_groups():
    means = torch.tensor([[0.1, 0.2, 0.3]] * 3)
    av = Avatar(means, torch.zeros(3, 3), torch.tensor([[1.0, 0, 0, 0]] * 3), torch.zeros(3),
                torch.zeros(3, 1, 3), torch.tensor([STATIC, RIGID, FACE]),
                torch.tensor([[0, 1, 2]] * 3), torch.tensor([[0.5, 0.25, 0.25]] * 3))
    rot = quat_to_rotmat(torch.tensor([[0.9, 0.1, -0.3, 0.2]]))[0]
    pose = torch.eye(4)
    pose[:3, :3], pose[:3, 3] = rot, torch.tensor([0.0, 0.1, 0.6])
    deform = torch.tensor([[0.04, 0, 0], [0, 0.08, 0], [0, 0, 0.12]])
    out = av.posed(pose, deform)
    torch.testing.assert_close(out["means"][0], means[0])
    torch.testing.assert_close(out["means"][1], rot @ means[1] + pose[:3, 3])
    moved = means[2] + torch.tensor([0.02, 0.02, 0.03])
    torch.testing.assert_close(out["means"][2], rot @ moved + pose[:3, 3])
    torch.testing.assert_close(quat_to_rotmat(out["quats"][1:2])[0], rot)
    torch.testing.assert_close(out["quats"][0], torch.tensor([1.0, 0, 0, 0]))
