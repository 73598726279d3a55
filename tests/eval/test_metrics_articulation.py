"""Mouth opening, closure error on bilabials, opening correlation: synthetic tracks."""

from __future__ import annotations

import numpy as np
import pytest

from pdgs.eval.metrics.articulation import bilabial_token_ids, closure_error, mouth_opening, opening_correlation
from pdgs.eval.metrics.landmarks import MP_LIPS, lips_column
from pdgs.eval.metrics.result import NotComputed
from pdgs.phonemes import phone_to_id


def test_mouth_opening_is_the_13_14_gap():
    pts = np.zeros((3, len(MP_LIPS), 2))
    pts[:, lips_column(14), 1] = [0.0, 3.0, 10.0]
    pts[:, lips_column(14), 0] = [0.0, 4.0, 0.0]
    np.testing.assert_allclose(mouth_opening(pts), [0.0, 5.0, 10.0])
    with pytest.raises(ValueError):
        mouth_opening(np.zeros((3, 20, 2)))


def test_bilabial_ids_are_p_b_m():
    assert set(bilabial_token_ids()) == {phone_to_id("P"), phone_to_id("B"), phone_to_id("M")}


def test_closure_error_on_bilabial_frames_only():
    p, b, aa = phone_to_id("P"), phone_to_id("B"), phone_to_id("AA")
    tokens = np.array([aa, p, p, aa, b, aa])
    real = np.array([10.0, 0.0, 0.0, 12.0, 1.0, 9.0])
    rendered = np.array([0.0, 2.0, 4.0, 0.0, 1.0, 0.0])  # leaky on /p/, huge errors elsewhere ignored
    assert closure_error(rendered, real, tokens) == pytest.approx((2 + 4 + 0) / 3)
    rendered[2] = np.nan  # a frame without a detected mouth is left out
    assert closure_error(rendered, real, tokens) == pytest.approx((2 + 0) / 2)
    assert closure_error(rendered, real, tokens, bilabial_ids=(b,)) == pytest.approx(0.0)
    r = closure_error(rendered, real, np.full(6, aa))
    assert isinstance(r, NotComputed) and "bilabial" in r.reason
    with pytest.raises(ValueError):
        closure_error(rendered, real, tokens[:4])


def test_opening_correlation():
    t = np.linspace(0, 4 * np.pi, 100)
    real = 5 + 4 * np.sin(t)
    assert opening_correlation(2 * real + 1, real) == pytest.approx(1.0)
    assert opening_correlation(-real, real) == pytest.approx(-1.0)
    assert abs(opening_correlation(np.cos(t), np.sin(t))) < 0.05
    shifted = np.roll(real, 3)
    expected = np.corrcoef(shifted, real)[0, 1]
    assert opening_correlation(shifted, real) == pytest.approx(expected)
    assert isinstance(opening_correlation(np.ones(100), real), NotComputed)
    with_nan = real.copy()
    with_nan[5] = np.nan
    assert opening_correlation(with_nan, real) == pytest.approx(1.0)
