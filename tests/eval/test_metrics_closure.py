"""Closure statistics on synthetic lip tracks with known answers (pdgs.eval.metrics.closure)."""

from __future__ import annotations

import numpy as np
import pytest

from pdgs.eval.metrics.closure import (
    CLOSED_BELOW,
    closure_stats,
    lip_gap,
    lip_jitter,
    lip_measures,
    mouth_width,
    segment_minima,
)
from pdgs.eval.metrics.result import NotComputed

FPS = 25.0


def _mesh(gaps, widths=None, eye=100.0):
    """Mesh points [T, 478, 2] with inner-lip gap `gaps` x mouth width and mouth width `widths` x eye."""
    gaps = np.asarray(gaps, float)
    widths = np.full(len(gaps), 0.5) if widths is None else np.asarray(widths, float)
    pts = np.zeros((len(gaps), 478, 2))
    w = widths * eye
    pts[:, 61, 0], pts[:, 291, 0] = 100 - w / 2, 100 + w / 2
    pts[:, 13, 1], pts[:, 14, 1] = 200.0, 200.0 + gaps * w
    pts[:, 33, 0], pts[:, 263, 0] = 100 - eye / 2, 100 + eye / 2
    return pts


def test_gap_and_width_are_scale_free():
    pts = _mesh([0.0, 0.1, 0.3], [0.4, 0.5, 0.6])
    np.testing.assert_allclose(lip_gap(pts), [0.0, 0.1, 0.3])
    np.testing.assert_allclose(mouth_width(pts), [0.4, 0.5, 0.6])
    g2, w2 = lip_measures(np.concatenate([pts * 3, np.ones((3, 478, 1))], axis=2))  # z ignored
    np.testing.assert_allclose(g2, [0.0, 0.1, 0.3])
    np.testing.assert_allclose(w2, [0.4, 0.5, 0.6])
    pts[1] = np.nan
    assert np.isnan(lip_gap(pts)[1])
    with pytest.raises(ValueError):
        lip_gap(np.zeros((3, 40, 2)))


def test_a_one_frame_closure_between_frame_centres_counts():
    gap = np.full(50, 0.2)
    gap[13] = 0.01  # frame 13 shows [0.52, 0.56): the closure the aligner put just before it
    # /p/ [0.505, 0.535): no frame centre inside (12.5 / 25 = 0.50, 13.5 / 25 = 0.54)
    s = closure_stats(gap, [(0.0, 0.505, "AA"), (0.505, 0.535, "P"), (0.535, 2.0, "AA")], FPS)
    assert s["n_segments"] == 1 and s["closure_rate"] == 1.0
    assert s["median_segment_min"] == pytest.approx(0.01)


def test_widening_is_one_frame_each_side_not_more():
    gap = np.full(50, 0.2)
    gap[20] = 0.0  # two frames after the /b/ frames 16-17 (0.64-0.72 s): outside the +-1 frame
    iv = [(0.0, 0.64, "SIL"), (0.64, 0.72, "B"), (0.72, 2.0, "AA")]
    assert closure_stats(gap, iv, FPS)["closure_rate"] == 0.0
    gap[18] = 0.03  # one frame after: counts
    s = closure_stats(gap, iv, FPS)
    assert s["closure_rate"] == 1.0 and s["median_segment_min"] == pytest.approx(0.03)


def test_closure_rate_median_and_threshold():
    gap = np.full(100, 0.2)
    iv = [(0.0, 0.4, "AA"), (0.4, 0.48, "P"), (0.48, 1.0, "AA"), (1.0, 1.08, "M1"), (1.08, 1.6, "IY"),
          (1.6, 1.68, "b"), (1.68, 4.0, "AA")]
    gap[10:12] = [0.05, 0.04]  # /p/ frames 10-11: closed (0.04)
    gap[25:27] = CLOSED_BELOW  # /m/ at exactly the threshold: not closed
    # /b/ frames 40-41 stay open at 0.2
    assert list(segment_minima(gap, iv, FPS)) == pytest.approx([0.04, CLOSED_BELOW, 0.2])
    s = closure_stats(gap, iv, FPS)
    assert s["n_segments"] == 3 and s["closure_rate"] == pytest.approx(1 / 3)
    assert s["median_segment_min"] == pytest.approx(CLOSED_BELOW)
    gap[39:43] = np.nan  # a segment with no face at all is left out
    s = closure_stats(gap, iv, FPS)
    assert s["n_segments"] == 2 and s["closure_rate"] == pytest.approx(0.5)


def test_label_order_and_stress_are_normalised():
    gap = np.full(30, 0.2)
    gap[5] = 0.0
    a = closure_stats(gap, [(0.0, 0.2, "AA1"), (0.2, 0.24, "p"), (0.24, 1.2, "AE")], FPS)
    b = closure_stats(gap, [("AA1", 0.0, 0.2), ("p", 0.2, 0.24), ("AE", 0.24, 1.2)], FPS)
    assert a == b and a["closure_rate"] == 1.0


def test_rest_gap_uses_long_silences_minus_their_ends():
    gap = np.full(200, 0.5)
    # SIL [1.0, 2.6): 1.6 s; its inner part [1.2, 2.4) holds frames 30..59 (centres 1.22..2.38)
    gap[25:65] = 0.3  # the ends (frames 25-29 and 60-64) are 0.3 ...
    gap[30:60] = 0.02  # ... the inside closed
    sp = (3.0, 3.9, "SP")  # 0.9 s: too short, left out even though its gap is huge
    iv = [(0.0, 1.0, "AA"), (1.0, 2.6, "SIL"), (2.6, 3.0, "AA"), sp, (3.9, 8.0, "AA")]
    s = closure_stats(gap, iv, FPS)
    assert s["rest_gap"] == pytest.approx(0.02)
    gap[30:45] = 0.04
    assert closure_stats(gap, iv, FPS)["rest_gap"] == pytest.approx(0.03)  # median of 15 x 0.04, 15 x 0.02
    short = closure_stats(gap, [(0.0, 1.0, "AA"), (1.0, 1.9, "SIL"), (1.9, 8.0, "AA")], FPS)
    assert isinstance(short["rest_gap"], NotComputed)
    exactly = closure_stats(gap, [(0.0, 1.0, "AA"), (1.0, 2.0, "sil"), (2.0, 8.0, "AA")], FPS)
    assert exactly["rest_gap"] == pytest.approx(np.median(gap[30:50]))  # 1.0 s counts, frames 30-49


def test_open_vowel_gap_at_centre_frames():
    gap = np.linspace(0.0, 0.99, 100)  # frame t has gap t / 100
    iv = [(0.0, 0.2, "SIL"), (0.2, 0.4, "AA"), (0.4, 0.6, "K"), (0.6, 1.0, "ER0"), (1.0, 4.0, "IY")]
    s = closure_stats(gap, iv, FPS)
    # AA centre 0.3 s -> frame 7; ER centre 0.8 s -> frame 20; median of (0.07, 0.20)
    assert s["open_vowel_gap"] == pytest.approx((0.07 + 0.20) / 2)
    assert isinstance(closure_stats(gap, [(0.0, 4.0, "IY")], FPS)["open_vowel_gap"], NotComputed)
    assert isinstance(s["closure_rate"], NotComputed) and s["n_segments"] == 0


def test_rounding_ratio():
    gap = np.full(100, 0.1)
    width = np.full(100, 0.5)
    iv = [(0.0, 0.4, "UW"), (0.4, 0.8, "IY"), (0.8, 1.2, "W"), (1.2, 1.6, "EH"), (1.6, 4.0, "SIL")]
    width[5], width[25] = 0.3, 0.35  # UW centre 0.2 s -> frame 5, W 1.0 s -> frame 25
    width[15], width[35] = 0.6, 0.6  # IY frame 15, EH frame 35
    s = closure_stats(gap, iv, FPS, width=width)
    assert s["rounding_ratio"] == pytest.approx(0.325 / 0.6)
    assert isinstance(closure_stats(gap, iv, FPS)["rounding_ratio"], NotComputed)
    assert isinstance(closure_stats(gap, iv[1:2], FPS, width=width)["rounding_ratio"], NotComputed)
    with pytest.raises(ValueError):
        closure_stats(gap, iv, FPS, width=width[:50])


def test_lip_jitter_sees_flutter_in_speech_not_in_silence():
    iv = [(0.0, 2.0, "AA"), (2.0, 4.0, "SIL")]  # frames 0-49 speech, 50-99 silence
    smooth = np.linspace(0.1, 0.3, 100)
    assert lip_jitter(smooth, iv, FPS) == pytest.approx(0.0, abs=1e-12)
    flutter = smooth.copy()
    flutter[0:50:2] += 0.1  # open-shut-open inside the vowel: every speech frame 0.05 off the line
    assert lip_jitter(flutter, iv, FPS) == pytest.approx(0.1)
    silent_flutter = smooth.copy()
    silent_flutter[52:100:2] += 0.1  # the same flutter in the silence does not count
    assert lip_jitter(silent_flutter, iv, FPS) == pytest.approx(0.0, abs=1e-12)
    assert closure_stats(flutter, iv, FPS)["lip_jitter"] == pytest.approx(0.1)
    no_face = flutter.copy()
    no_face[:51] = np.nan
    assert isinstance(lip_jitter(no_face, iv, FPS), NotComputed)
    assert isinstance(lip_jitter(smooth, [(0.0, 4.0, "SIL")], FPS), NotComputed)


def test_other_frame_rates_and_intervals_past_the_track():
    gap = np.full(30, 0.2)  # 1 s at 30 fps
    gap[15] = 0.0  # frame 15 shows [0.5, 0.533)
    s = closure_stats(gap, [(0.0, 0.5, "AA"), (0.5, 0.52, "M"), (0.52, 1.0, "AA"), (1.0, 1.1, "P")], 30.0)
    assert s["n_segments"] == 1 and s["closure_rate"] == 1.0  # the /p/ after the track's end is left out


def test_closure_ladder_and_grid_never_import_torch():
    import subprocess
    import sys

    code = ("import sys, numpy as np\n"
            "import pdgs.eval.ladder, pdgs.eval.grid\n"
            "from pdgs.eval.metrics.closure import closure_stats, track_frames\n"
            "gap, width = track_frames(np.zeros((2, 64, 64, 3), np.uint8))\n"
            "assert np.isnan(gap).all() and closure_stats(gap, [(0.0, 0.08, 'P')], width=width)['n_segments'] == 0\n"
            "assert 'torch' not in sys.modules, 'torch imported'\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr[-2000:]
