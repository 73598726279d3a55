"""LMD per frame: known answers of the per-frame distance and the worst window, the note naming the
window's phones, lmd_frames.json's round trip, report.md's lines and the plot of two tracks."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from pdgs.eval.metrics import lmd_track
from pdgs.eval.metrics.gate_plot import plot_over_phones
from pdgs.eval.metrics.landmarks import lmd, lmd_frames, worst_window
from pdgs.eval.metrics.result import NotComputed


def _square(t: int) -> np.ndarray:
    return np.tile(np.array([[0.0, 0.0], [4.0, 0.0], [4.0, 4.0], [0.0, 4.0]]), (t, 1, 1))


def test_lmd_frames_known_answers_and_missing_frames():
    real = _square(4)
    pred = real.copy()
    pred[1, 0] += [2.0, 0.0]  # one point of frame 1 moves 2 px: centring spreads it over the four
    pred[2] += [7.0, -1.0]  # frame 2 moves whole: no distance
    pred[3, 2] = np.nan  # frame 3 lost its landmarks
    d = lmd_frames(pred, real)
    expected_1 = (np.hypot(1.5, 0) + 3 * np.hypot(0.5, 0)) / 4
    assert d[0] == 0.0 and d[1] == pytest.approx(expected_1) and d[2] == pytest.approx(0.0) and np.isnan(d[3])
    assert lmd(pred, real) == pytest.approx(expected_1 / 3)  # the mean over the three finite frames
    assert lmd_frames(pred, real, center=False)[2] == pytest.approx(np.hypot(7, 1))
    assert isinstance(lmd(np.full_like(real, np.nan), real), NotComputed)
    with pytest.raises(ValueError):
        lmd_frames(pred[:, :3], real)


def test_worst_window_known_answers():
    d = np.array([1.0, 1.0, 5.0, 4.0, 1.0, np.nan, 9.0, 1.0])
    assert worst_window(d, 2) == (5, 7)  # the NaN frame does not count: the window's mean is 9
    assert worst_window(d[:5], 3) == (1, 4)  # (1 + 5 + 4) / 3: the first of two equal windows
    assert worst_window(d[:3], 10) == (0, 3)  # shorter than the window: the whole track
    assert worst_window(np.full(4, np.nan), 2) is None


def test_worst_note_names_frames_times_and_phones():
    d = np.array([1.0] * 10 + [3.0] * 5 + [1.0] * 10)  # frames 10-14 of 25 at 10 fps: 1.0-1.5 s
    intervals = [(0.0, 0.9, "SIL"), (0.9, 1.2, "EY"), (1.2, 1.3, "EY"), (1.3, 2.5, "D")]
    note = lmd_track.worst_note(d, intervals, fps=10.0, first_frame=100)
    assert note == "frames 110-114 (1.00-1.50 s: EY D): 3.00 px, the other frames 1.00 px"
    assert isinstance(lmd_track.worst_note(np.full(5, np.nan), intervals, fps=10.0), NotComputed)


def test_lmd_track_round_trip_report_lines_and_plot(tmp_path):
    ids = np.arange(40, 80)
    dl = np.linspace(0.5, 2.0, len(ids))
    dl[3] = np.nan
    tracks = {"dlib 48-67": dl, "mediapipe lips": dl * 0.8}
    intervals = [(0.0, 0.5, "SIL"), (0.5, 0.6, "M"), (0.6, 1.6, "AA")]
    assert lmd_track.report_lines(tmp_path) == []  # nothing written yet: no section
    lmd_track.write_lmd_track(tmp_path, ids, tracks, intervals, 25.0)
    frames, back = lmd_track.read_lmd_track(tmp_path / lmd_track.JSON)
    assert frames.tolist() == ids.tolist() and set(back) == set(tracks)
    np.testing.assert_allclose(back["dlib 48-67"], dl, atol=1e-4)  # NaN stays NaN (null in the JSON)
    lines = lmd_track.report_lines(tmp_path)
    assert "## LMD per frame" in lines and "![lmd.png](lmd.png)" in lines
    assert any(line.startswith("- dlib 48-67: frames 68-79 (1.12-1.60 s: AA)") for line in lines)
    img = cv2.imread(str(tmp_path / lmd_track.PNG))
    assert img is not None and img.shape[1] > 600
    b, g, r = (img[..., i].astype(int) for i in range(3))
    assert ((r > 200) & (g > 110) & (g < 160) & (b < 70)).sum() > 50  # the second track's orange line
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # atomic: no temporaries left
    with pytest.raises(ValueError):
        plot_over_phones(np.arange(3), {"a": np.arange(4)}, intervals, tmp_path / "bad.png", "bad", "px")
