"""Adaptive density control keeps the avatar, its bindings and the optimizer state in step."""

from __future__ import annotations

import torch

from pdgs.groups import FACE, RIGID, STATIC
from pdgs.trainer.avatar import Avatar
from pdgs.trainer.densify import Densifier, DensifyConfig


def _avatar(n=10):
    torch.manual_seed(0)
    group = torch.tensor([FACE, RIGID, STATIC] * 4)[:n]
    return Avatar(torch.randn(n, 3), torch.log(torch.full((n, 3), 0.01)), torch.randn(n, 4),
                  torch.zeros(n), torch.randn(n, 4, 3), group, torch.randint(0, 5, (n, 3)), torch.rand(n, 3))


def _optimizer(avatar):
    opt = torch.optim.Adam([{"params": [getattr(avatar, k)], "lr": 1e-3} for k in Avatar.PARAMS])
    loss = sum(getattr(avatar, k).square().sum() for k in Avatar.PARAMS)
    loss.backward()
    opt.step()
    return opt


def test_clone_split_prune_keep_bindings_and_optimizer_in_step():
    av = _avatar()
    opt = _optimizer(av)
    with torch.no_grad():
        av.log_scales[1] = torch.log(torch.tensor(0.5))  # big: split
        av.opacity_raw[2] = -10.0  # transparent: pruned
    cfg = DensifyConfig(start=0, interval=1, budget=100, percent_dense=0.1, max_world_scale=1.0)
    d = Densifier(cfg, extent=1.0, n=10)
    grad = torch.zeros(10, 2)
    grad[0] = 1.0  # small and hot: cloned
    grad[1] = 1.0  # big and hot: split
    d.accumulate(grad, torch.ones(10), 64, 64)
    bind0 = av.bind_vertices[0].clone()
    done = d.maybe_step(1, av, opt)
    assert done["cloned"] == 1 and done["split"] == 1 and done["pruned"] == 2  # parent 1 and transparent 2
    assert len(av) == 10 + 1 + 2 - 2 == done["total"]
    # clone of 0 at the end of the originals, then the two children of 1
    assert torch.equal(av.bind_vertices[8], bind0) and av.group[8] == FACE
    assert (av.group[9:] == RIGID).all() and torch.exp(av.log_scales[9:]).max() < 0.5
    for k in Avatar.PARAMS:
        p = getattr(av, k)
        assert opt.state[p]["exp_avg"].shape == p.shape
        assert sum(q is p for g in opt.param_groups for q in g["params"]) == 1
    assert d.grad_sum.shape == (len(av),)


def test_budget_caps_growth():
    av = _avatar()
    opt = _optimizer(av)
    d = Densifier(DensifyConfig(start=0, interval=1, budget=12, min_opacity=0.0), extent=1.0, n=10)
    d.accumulate(torch.ones(10, 2), torch.ones(10), 64, 64)
    d.maybe_step(1, av, opt)
    assert len(av) == 12


def test_opacity_reset():
    av = _avatar()
    opt = _optimizer(av)
    with torch.no_grad():
        av.opacity_raw.fill_(3.0)
    d = Densifier(DensifyConfig(start=10, opacity_reset_interval=5), extent=1.0, n=10)
    assert d.maybe_step(5, av, opt).get("opacity_reset")
    assert torch.sigmoid(av.opacity_raw).max() <= 0.0100001
