"""The upper-face motion measure: known answers on synthetic deformations."""

from __future__ import annotations

import numpy as np
import pytest

from pdgs.eval.metrics.result import NotComputed
from pdgs.eval.metrics.upper_face import UPPER_FACE_IDS, upper_face_motion, upper_face_track


def test_only_the_eye_and_brow_points_count():
    d = np.zeros((10, 478, 3))
    d[:, 13] = 0.01  # the lips move 10 mm: not the upper face
    assert upper_face_motion(d) == 0.0
    d[:, UPPER_FACE_IDS, 1] = 0.002  # every eye/brow point 2 mm up
    assert upper_face_motion(d) == pytest.approx(2.0)
    d[:, UPPER_FACE_IDS[:26], 1] = 0.0  # half of them still: the mean over the points
    assert upper_face_track(d) == pytest.approx(np.full(10, 1.0))


def test_the_median_over_frames_leaves_out_blinks():
    d = np.zeros((40, 478, 3))
    d[:, UPPER_FACE_IDS, 2] = 0.001
    d[5:7, UPPER_FACE_IDS, 1] = 0.02  # a blink of two frames: far, but rare
    assert upper_face_motion(d) == pytest.approx(1.0)


def test_bad_shapes_and_no_deformation():
    with pytest.raises(ValueError, match="deform must be"):
        upper_face_track(np.zeros((3, 100, 3)))
    assert isinstance(upper_face_motion(None), NotComputed)
    assert isinstance(upper_face_motion(np.zeros((0, 478, 3))), NotComputed)


def test_the_points_are_mediapipes_eyes_and_brows():
    fmc = pytest.importorskip("mediapipe.python.solutions.face_mesh_connections")
    want = {i for name in ("LEFT_EYE", "RIGHT_EYE", "LEFT_EYEBROW", "RIGHT_EYEBROW")
            for e in getattr(fmc, f"FACEMESH_{name}") for i in e}
    assert set(UPPER_FACE_IDS.tolist()) == want
