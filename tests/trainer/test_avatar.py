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


def test_static_gaussians_follow_the_head_by_their_weight_and_learn_it():
    """follow 0: the torso stays; 1: it moves as the head moved since the reference pose; the
    weight gets a gradient from an image-space loss (it is learned)."""
    from pdgs.trainer.avatar import head_motion

    means = torch.tensor([[0.1, -0.2, 1.0]] * 3)
    ref = torch.eye(4)
    ref[:3, 3] = torch.tensor([0.0, 0.0, 0.9])
    rot = quat_to_rotmat(torch.tensor([[0.98, 0.05, 0.15, 0.0]]))[0]
    pose = torch.eye(4)
    pose[:3, :3], pose[:3, 3] = rot, torch.tensor([0.02, 0.0, 0.92])
    av = Avatar(means, torch.zeros(3, 3), torch.tensor([[1.0, 0, 0, 0]] * 3), torch.zeros(3),
                torch.zeros(3, 1, 3), torch.tensor([STATIC] * 3), torch.zeros(3, 3, dtype=torch.long),
                torch.zeros(3, 3), follow=torch.tensor([0.0, 1.0, 0.5]), reference_pose=ref)
    out = av.posed(pose)
    rel = head_motion(pose, ref)
    torch.testing.assert_close(out["means"][0], means[0])
    torch.testing.assert_close(out["means"][1], rel[:3, :3] @ means[1] + rel[:3, 3])
    torch.testing.assert_close(out["means"][2], 0.5 * (means[2] + out["means"][1]))
    torch.testing.assert_close(quat_to_rotmat(out["quats"][1:2])[0], rel[:3, :3])
    torch.testing.assert_close(av.posed(ref)["means"], means)  # at the reference nothing has moved
    out["means"][:, 0].sum().backward()
    assert av.follow.grad is not None and av.follow.grad[1:].abs().min() > 0


def test_what_does_not_follow_the_head_follows_the_torso():
    """A torso motion s moves a static Gaussian by (1 - follow) s on top of its head-following part;
    face and rigid Gaussians never; no torso given is the same as s = 0."""
    means = torch.tensor([[0.1, -0.2, 1.0]] * 3 + [[0.0, 0.0, 0.1]])
    ref = torch.eye(4)
    ref[:3, 3] = torch.tensor([0.0, 0.0, 0.9])
    pose = ref.clone()
    pose[:3, 3] += torch.tensor([0.01, 0.02, 0.0])
    av = Avatar(means, torch.zeros(4, 3), torch.tensor([[1.0, 0, 0, 0]] * 4), torch.zeros(4),
                torch.zeros(4, 1, 3), torch.tensor([STATIC] * 3 + [RIGID]), torch.zeros(4, 3, dtype=torch.long),
                torch.zeros(4, 3), follow=torch.tensor([0.0, 1.0, 0.25, 0.0]), reference_pose=ref)
    s = torch.tensor([0.004, -0.01, 0.002])
    base, moved = av.posed(pose)["means"], av.posed(pose, torso=s)["means"]
    torch.testing.assert_close(moved - base, torch.stack([s, 0 * s, 0.75 * s, 0 * s]))
    torch.testing.assert_close(av.posed(pose, torso=torch.zeros(3))["means"], base)
    # the affine torso motion [A | s] (trainer/torso.py): (1 - follow) (A x + s - x); [I | s] is s alone
    same = torch.cat([torch.eye(3), s[:, None]], 1)
    torch.testing.assert_close(av.posed(pose, torso=same)["means"], moved)
    affine = same + torch.tensor([[0.02, 0.01, 0.0, 0.0], [0.0, -0.03, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0]])
    x = means[0]
    want = affine[:, :3] @ x + affine[:, 3] - x
    got = av.posed(pose, torso=affine)["means"] - base
    torch.testing.assert_close(got, torch.stack([want, 0 * want, 0.75 * want, 0 * want]))


def test_an_optimiser_state_of_before_the_follow_weights_resumes():
    from pdgs.trainer.train import _with_new_groups

    old_params = [torch.nn.Parameter(torch.zeros(4)) for _ in range(6)]
    names = list(Avatar.PARAMS)
    old = torch.optim.Adam([{"params": [p], "name": k, "lr": 0.0} for p, k in zip(old_params, names[:6], strict=True)])
    old_params[0].grad = torch.ones(4)
    old.step()
    new_params = [torch.nn.Parameter(torch.zeros(4)) for _ in range(7)]
    new = torch.optim.Adam([{"params": [p], "name": k, "lr": 0.0} for p, k in zip(new_params, names, strict=True)])
    new.load_state_dict(_with_new_groups(old.state_dict(), new))
    assert [g["name"] for g in new.param_groups] == names
    torch.testing.assert_close(new.state[new_params[0]]["exp_avg_sq"], old.state[old_params[0]]["exp_avg_sq"])
    assert new_params[6] not in new.state


def test_a_follow_field_gives_neighbours_one_weight_and_learns():
    """With a follow field (optim.follow_cell) a static Gaussian takes the field's bilinear value
    where its mean projects (x / z, y / z): the same for two at one place but different depths, the
    node's value on a node, the mean of two nodes half-way; others 0. The field, not the per-Gaussian
    weights, gets the gradient; the checkpoint's arguments rebuild the same weights."""
    means = torch.tensor([[0.0, 0.0, 1.0], [0.0, 0.0, 2.0], [0.05, 0.0, 1.0], [0.0, 0.0, 1.0]])
    ref = torch.eye(4)
    av = Avatar(means, torch.zeros(4, 3), torch.tensor([[1.0, 0, 0, 0]] * 4), torch.zeros(4),
                torch.zeros(4, 1, 3), torch.tensor([STATIC] * 3 + [FACE]), torch.zeros(4, 3, dtype=torch.long),
                torch.zeros(4, 3), reference_pose=ref)
    av.use_follow_field((-0.1, -0.1, 0.1, 0.1), 0.1)
    assert av.follow_grid.shape == (3, 3) and float(av.follow_weights().abs().max()) == 0.0  # starts at 0
    with torch.no_grad():
        av.follow_grid[1, 1] = 0.8
    torch.testing.assert_close(av.follow_weights(), torch.tensor([0.8, 0.8, 0.4, 0.0]))
    pose = ref.clone()
    pose[:3, 3] = torch.tensor([0.01, 0.0, 0.0])  # the head moved 1 cm to the side
    av.posed(pose)["means"][:, 0].sum().backward()
    assert av.follow.grad is None and float(av.follow_grid.grad[1, 1]) > 0
    again = Avatar(**av.arguments())
    torch.testing.assert_close(again.follow_weights(), av.follow_weights())
    torch.testing.assert_close(again.arguments()["follow"], torch.tensor([0.8, 0.8, 0.4, 0.0]))


