"""The torso's own motion (trainer/torso.py) on synthetic frames with a known motion: the shift in
pixels, its metres at the seeding frame's depth, zeros where no torso shows, weak peaks filled."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import pytest

from pdgs.trainer import torso

S = 96


@dataclass
class _Camera:
    fx: float = 120.0
    fy: float = 110.0


class _Clip:
    """What torso_track reads of a dataset: a textured torso (the lower half) that moves by
    shifts [T, 2] px over a still textured plate, the chin at row `chin`."""

    def __init__(self, shifts, chin=48.0):
        rng = np.random.default_rng(0)
        self.size, self.n_frames = S, len(shifts)
        self.shifts = np.asarray(shifts, np.float64)
        self._plate = cv2.GaussianBlur(rng.uniform(0, 255, (S, S, 3)).astype(np.float32), (0, 0), 3)
        body = np.zeros((S, S), np.float32)
        body[S // 2 - 6:, 12:S - 12] = 1.0  # shoulders to the bottom
        self._body = body
        self._cloth = cv2.GaussianBlur(rng.uniform(0, 255, (S, S, 3)).astype(np.float32), (0, 0), 1.5)
        lm = np.zeros((len(shifts), 478, 3), np.float32)
        lm[:, torso.CHIN, 1] = chin
        self.landmarks = lm
        self.head_pose = np.repeat(np.eye(4)[None], len(shifts), 0)
        self.head_pose[:, 2, 3] = 0.8

    def _warp(self, img, t):
        m = np.float32([[1, 0, self.shifts[t, 0]], [0, 1, self.shifts[t, 1]]])
        return cv2.warpAffine(img, m, (S, S), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)

    def mask(self, kind, t):
        assert kind == "person"
        return (self._warp(self._body, t) * 255).astype(np.uint8)

    def frame(self, t):
        body = self._warp(self._body, t)[..., None]
        return (self._plate * (1 - body) + self._warp(self._cloth, t) * body).clip(0, 255).astype(np.uint8)

    def camera(self, t):
        return _Camera()


def test_a_known_torso_motion_is_measured_in_metres_at_the_seeding_depth():
    shifts = np.array([[0, 0], [2, 1], [4, -1], [5, -3], [3, -2], [1.5, 0.5], [-2, 2], [-3, 1]])
    clip = _Clip(shifts)
    ref = 2
    got = torso.torso_track(clip, ref)
    assert got.shape == (8, 3) and got.dtype == np.float32
    px = np.stack([got[:, 0] * 120.0 / 0.8, got[:, 1] * 110.0 / 0.8], 1)
    # the median over 5 frames smooths these few frames: compare with the smoothed truth
    want = torso.clean_shifts(shifts - shifts[ref], np.ones(8))
    want = want - want[ref]
    np.testing.assert_allclose(px, want, atol=0.5)  # sub-pixel: phase correlation of a 48-row band
    assert np.all(got[:, 2] == 0) and np.all(got[ref] == 0)
    raw, _ = torso.image_shifts([torso.torso_image(clip.frame(t), clip.mask("person", t), 48) for t in range(8)],
                                torso.torso_image(clip.frame(0), clip.mask("person", 0), 48))
    np.testing.assert_allclose(raw, shifts, atol=0.5)  # each frame's own shift, content right / down


def test_no_torso_below_the_chin_is_no_motion():
    clip = _Clip(np.array([[0, 0], [3, 2], [5, 1]]), chin=S - 3)
    assert torso.band_start(clip.landmarks[:, torso.CHIN, 1], S) is None
    np.testing.assert_array_equal(torso.torso_track(clip, 0), np.zeros((3, 3), np.float32))


def test_weak_peaks_take_their_neighbours_and_the_median_removes_a_spike():
    shifts = np.array([[0, 0], [1, 0], [9, 9], [3, 0], [4, 0], [40, -40], [6, 0]], np.float64)
    responses = np.array([1, 1, 1, 1, 1, 0.01, 1])
    out = torso.clean_shifts(shifts, responses, smooth=1)
    assert out[5] == pytest.approx([5.0, 0.0])  # interpolated (4 and 6), then the median of 4, 5, 6
    assert out[2] == pytest.approx([3.0, 0.0])  # the spike at 2: the median of 1, 9, 3
    np.testing.assert_array_equal(torso.clean_shifts(shifts, np.zeros(7)), np.zeros_like(shifts))
