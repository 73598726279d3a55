"""Losses on known answers; LPIPS loads user weights (a small random set the test writes)."""

from __future__ import annotations

import pytest
import torch

from pdgs.errors import PdgsError
from pdgs.trainer.losses import Lpips, dssim, l1, lip_landmark_loss, mouth_l1, ssim


def test_ssim_known_answers():
    g = torch.Generator().manual_seed(0)
    a = torch.rand(32, 40, 3, generator=g)
    assert abs(float(ssim(a, a)) - 1.0) < 1e-6 and float(dssim(a, a)) < 1e-6
    b = torch.rand(32, 40, 3, generator=g)
    assert float(ssim(a, b)) < 0.1  # independent noise
    assert float(ssim(a, (a + 0.05 * b).clamp(0, 1))) > float(ssim(a, (a + 0.3 * b).clamp(0, 1)))
    assert float(l1(a, a + 0.25)) == pytest.approx(0.25)


def test_lpips_loads_user_weights_and_measures(tmp_path):
    torch.manual_seed(0)
    ref = Lpips()
    state = {k: torch.randn_like(v) for k, v in ref.features.state_dict().items()}
    backbone = {f"features.{k}": v for k, v in state.items()}
    heads = {f"lin{i}.model.1.weight": torch.rand(1, c, 1, 1) for i, c in enumerate(Lpips.CHANNELS)}
    torch.save(backbone, tmp_path / "alexnet.pth")
    torch.save(heads, tmp_path / "alex.pth")
    model = Lpips.load([tmp_path / "alexnet.pth", tmp_path / "alex.pth"])
    a = torch.rand(64, 64, 3)
    assert float(model(a, a)) == 0.0
    assert float(model(a, (a + 0.2 * torch.rand(64, 64, 3)).clamp(0, 1))) > 0
    with pytest.raises(PdgsError, match="lack"):
        Lpips.load([tmp_path / "alex.pth"])
    with pytest.raises(PdgsError, match="cannot load"):
        Lpips.load([tmp_path / "missing.pth"])


def test_lip_landmark_loss_is_the_pixel_distance():
    verts = torch.tensor([[0.0, 0.0, 0.5], [0.01, 0.02, 0.5]], requires_grad=True)
    pose = torch.eye(4)
    pose[2, 3] = 0.1
    uv = torch.tensor([[64.0, 64.0], [64.0 + 500 * 0.01 / 0.6, 64.0 + 500 * 0.02 / 0.6]])
    assert float(lip_landmark_loss(verts, pose, 500, 500, 64, 64, uv, 128)) < 1e-6
    loss = lip_landmark_loss(verts, pose, 500, 500, 64, 64, uv + torch.tensor([3.0, 4.0]), 128)
    assert float(loss) == pytest.approx(5.0 / 128, rel=1e-5)
    loss.backward()
    assert verts.grad.abs().sum() > 0


def test_mouth_l1_is_the_l1_of_the_box_around_the_lips():
    pred, target = torch.zeros(32, 32, 3), torch.zeros(32, 32, 3)
    target[9:14, 8:20] = 1.0  # exactly the box of these lips with margin 0.25 (width 8 -> 2 px a side)
    lips = torch.tensor([[10.0, 12.0], [18.0, 12.0], [14.0, 11.0], [14.0, 12.0]])
    assert float(mouth_l1(pred, target, lips, 0.25)) == pytest.approx(1.0)
    assert float(mouth_l1(pred, target, lips, 1.0)) < 1.0  # a wider box holds zeros too
    target[0, 0] = 5.0  # outside the box: no effect
    assert float(mouth_l1(pred, target, lips, 0.25)) == pytest.approx(1.0)
    assert float(mouth_l1(pred, target, lips + 100, 0.25)) == 0.0  # off the image


