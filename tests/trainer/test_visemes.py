"""The closure blend: the speaker's closed lips from the tracked motion, and the motion generator
pulling the lips onto them on /p b m/ frames."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from pdgs.errors import PdgsError
from pdgs.trainer.motion import MotionConfig, MotionGenerator
from pdgs.trainer.visemes import closure_pose_of, relative_gaps, seen_gaps

V = 478
ART = np.array([13, 14, 61, 291, 0, 17])


def _meshes(t=12):
    neutral = np.zeros((V, 3))
    neutral[61], neutral[291] = (-0.025, 0, 0), (0.025, 0, 0)  # a 5 cm mouth
    res = np.zeros((t, V, 3))
    res[:, 14, 1] = -0.001 * np.arange(t)  # frame k opens the lower lip by k mm
    return neutral, res


def test_the_pose_is_the_most_closed_sixth_of_the_bilabial_frames_and_at_least_four():
    neutral, res = _meshes()
    tokens = np.zeros(12, np.int64)
    tokens[[2, 3, 5, 8, 9, 11]] = 7  # /p/ on six frames: a sixth is one, so the four most closed: 2, 3, 5, 8
    pose, info = closure_pose_of(neutral, res, tokens, np.arange(12), ART, [7])
    assert info["frames"] == 4 and pose.shape == (len(ART), 3)
    np.testing.assert_allclose(pose[1], [0, -0.0045, 0], atol=1e-9)  # lower lip: mean of 2, 3, 5, 8 mm
    np.testing.assert_allclose(relative_gaps(neutral[None] + res[[4]]), [0.004 / 0.05])
    _, info_many = closure_pose_of(neutral, np.concatenate([res] * 3), np.full(36, 7), np.arange(36), ART, [7])
    assert info_many["frames"] == 6  # 36 /p/ frames: a sixth of them
    pose_train, _ = closure_pose_of(neutral, res, tokens, np.arange(5, 12), ART, [7])  # training frames only
    assert pose_train[1, 1] < pose[1, 1]
    with pytest.raises(PdgsError, match="closure_blend"):
        closure_pose_of(neutral, res, np.zeros(12, np.int64), np.arange(12), ART, [7])


def test_frames_are_ranked_by_the_gap_their_camera_sees():
    """Closed lips with the lower lip behind the upper one: a 3-D gap, none in the image."""
    neutral, res = _meshes()
    res[:] = 0
    tokens = np.zeros(12, np.int64)
    sel = [2, 3, 5, 8, 9, 11]
    tokens[sel] = 7
    for t, opening_mm, behind_mm in zip(sel, (0.5, 0.5, 3, 4, 5, 6), (8, 8, 0, 0, 0, 0), strict=True):
        res[t, 14] = (0, -opening_mm / 1000, behind_mm / 1000)
    front = lambda t, v: v[:, :2] * 1000.0  # noqa: E731 - a camera looking down z (pixels = mm)
    pose_3d, _ = closure_pose_of(neutral, res, tokens, np.arange(12), ART, [7])
    pose_img, info = closure_pose_of(neutral, res, tokens, np.arange(12), ART, [7], project=front)
    np.testing.assert_allclose(pose_3d[1, 1], -0.0045, atol=1e-9)  # 5, 8, 9, 11: the 8 mm step counts in 3-D
    np.testing.assert_allclose(pose_img[1, 1], -0.002, atol=1e-9)  # 2, 3, 5, 8: as the frames show the lips
    assert info["gap"] == pytest.approx(np.median([0.5, 0.5, 3, 4]) / 50)
    np.testing.assert_allclose(seen_gaps((neutral + res[2])[None], [2], front), [0.5 / 50])


def _model(blend=1.0):
    torch.manual_seed(0)
    lips = torch.tensor([1, 3, 5])
    pose = torch.tensor([[0.0, -1.0, 0.0]] * 3)
    m = MotionGenerator(MotionConfig(hidden=16, closure_blend=blend), audio_dim=20, vocab_size=41, num_vertices=8,
                        lip_vertices=lips, expression_basis=torch.randn(4, 8, 3), closure_pose=pose,
                        closure_tokens=torch.tensor([7, 9]))
    with torch.no_grad():
        for p in (m.exp_head.weight, m.lip_decoder[-1].weight):
            p.normal_(0, 0.1)
    return m.eval(), lips, pose


def test_bilabial_frames_take_the_closed_lips_and_their_neighbours_half():
    m, lips, pose = _model()
    g = torch.Generator().manual_seed(1)
    audio, blink = torch.randn(1, 9, 20, generator=g), torch.rand(1, 9, generator=g)
    ph = torch.full((1, 9), 3)
    ph[0, 4] = 9
    d = m(audio, ph, blink)[0]
    blended = m.cfg
    m.cfg = dataclasses.replace(blended, closure_blend=0.0)  # the same weights without the blend
    free = m(audio, ph, blink)[0]
    m.cfg = blended
    torch.testing.assert_close(d[0, 4][lips], pose)  # the /p/ frame: exactly the closed lips
    for t in (3, 5):  # beside it: halfway
        torch.testing.assert_close(d[0, t][lips], 0.5 * (free[0, t][lips] + pose))
    keep = [0, 2, 4, 6, 7]
    torch.testing.assert_close(d[0, :, keep], free[0, :, keep])  # the other vertices: untouched
    torch.testing.assert_close(d[0, [0, 1, 2, 6, 7, 8]], free[0, [0, 1, 2, 6, 7, 8]])
    np.testing.assert_array_equal(m.closure_weights(ph)[0].numpy(), [0, 0, 0, 0.5, 1, 0.5, 0, 0, 0])


def test_closure_blend_needs_its_pose():
    with pytest.raises(ValueError, match="closure pose"):
        MotionGenerator(MotionConfig(hidden=16, closure_blend=1.0), audio_dim=20, vocab_size=41, num_vertices=8,
                        lip_vertices=torch.tensor([1, 3, 5]), expression_basis=torch.randn(4, 8, 3))
    with pytest.raises(ValueError):
        MotionConfig(closure_blend=1.5)
