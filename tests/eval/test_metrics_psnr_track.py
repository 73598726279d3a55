"""Face PSNR per frame: known answers of the per-frame crop PSNR, the note naming where the motion
model loses most against the tracked deformation, psnr_frames.json's round trip (identical crops
included), report.md's lines and the plot (its axis spanning the dB values)."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from pdgs.eval.metrics import psnr_track
from pdgs.eval.metrics.gate_plot import plot_over_phones


def test_face_psnr_frames_known_answers():
    real = np.full((3, 8, 8, 3), 100, np.uint8)
    frames = real.copy()
    frames[0, 2:6, 2:6] = 110  # inside the box: every crop pixel 10 grey levels off
    frames[1, 0, 0] = 0  # outside the box: not counted
    box = (2, 2, 6, 6)
    d = psnr_track.face_psnr_frames(frames, real, box)
    assert d[0] == pytest.approx(10 * np.log10(255.0 ** 2 / 100.0))
    assert np.isinf(d[1]) and np.isinf(d[2])
    with pytest.raises(ValueError):
        psnr_track.face_psnr_frames(frames[:2], real, box)


def test_motion_loss_note_names_the_worst_half_second():
    tracked = np.full(25, 32.0)
    model = np.full(25, 31.0)
    model[10:15] = 28.0  # frames 10-14 at 10 fps: 1.0-1.5 s, 4 dB under the tracked render
    tracked[20] = np.inf  # an identical crop gives no loss to count
    intervals = [(0.0, 0.9, "SIL"), (0.9, 1.3, "EY"), (1.3, 2.5, "M")]
    note = psnr_track.motion_loss_note(model, tracked, intervals, fps=10.0, first_frame=700)
    assert note == "frames 710-714 (1.00-1.50 s: EY M): 4.00 dB, the other frames 1.00 dB"


def test_psnr_track_round_trip_report_lines_and_plot(tmp_path):
    ids = np.arange(684, 724)
    model = np.linspace(28.0, 31.0, len(ids))
    tracked = model + 1.5
    model[5] = np.inf  # an identical crop: null in the JSON, inf back
    intervals = [(0.0, 0.5, "SIL"), (0.5, 0.6, "M"), (0.6, 1.6, "AA")]
    assert psnr_track.report_lines(tmp_path) == []  # nothing written yet: no section
    psnr_track.write_psnr_track(tmp_path, ids, model, tracked, intervals, 25.0)
    frames, back = psnr_track.read_psnr_track(tmp_path / psnr_track.JSON)
    assert frames.tolist() == ids.tolist() and set(back) == {psnr_track.MODEL, psnr_track.TRACKED}
    np.testing.assert_allclose(back[psnr_track.MODEL], model, atol=1e-3)
    np.testing.assert_allclose(back[psnr_track.TRACKED], tracked, atol=1e-3)
    doc = json.loads((tmp_path / psnr_track.JSON).read_text())
    assert doc["face_psnr_db"][psnr_track.MODEL][5] is None and doc["format_version"] == 1
    assert doc["motion_loss_worst_window"].endswith(": 1.50 dB, the other frames 1.50 dB")
    lines = psnr_track.report_lines(tmp_path)
    assert "## Face PSNR per frame" in lines and "![psnr.png](psnr.png)" in lines
    assert any("loses most against the tracked deformation: frames 684-" in line for line in lines)
    img = cv2.imread(str(tmp_path / psnr_track.PNG))
    assert img is not None and img.shape[1] > 600
    b, g, r = (img[..., i].astype(int) for i in range(3))
    assert ((r > 200) & (g > 110) & (g < 160) & (b < 70)).sum() > 50  # the tracked track's orange line
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # atomic: no temporaries left
    doc["format_version"] = 2
    (tmp_path / psnr_track.JSON).write_text(json.dumps(doc))
    with pytest.raises(ValueError, match="format 2"):
        psnr_track.read_psnr_track(tmp_path / psnr_track.JSON)
    with pytest.raises(ValueError):
        psnr_track.write_psnr_track(tmp_path, ids[:3], model, None, intervals, 25.0)


def test_without_the_tracked_deformation_there_is_one_track_and_no_note(tmp_path):
    ids = np.arange(10)
    psnr_track.write_psnr_track(tmp_path, ids, np.full(10, 30.0), None, [], 25.0)
    frames, back = psnr_track.read_psnr_track(tmp_path / psnr_track.JSON)
    assert set(back) == {psnr_track.MODEL}
    assert json.loads((tmp_path / psnr_track.JSON).read_text())["motion_loss_worst_window"] is None
    assert not any("loses most" in line for line in psnr_track.report_lines(tmp_path))


def test_the_db_axis_spans_the_values_not_zero(tmp_path, monkeypatch):
    import matplotlib.axes

    seen = []
    real_set = matplotlib.axes.Axes.set_ylim

    def spy(self, *a, **k):
        seen.append(a)
        return real_set(self, *a, **k)

    monkeypatch.setattr(matplotlib.axes.Axes, "set_ylim", spy)
    t = np.arange(5) / 25.0
    plot_over_phones(t, {"a": np.full(5, 30.0) + np.arange(5)}, [], tmp_path / "db.png", "t", "dB", from_zero=False)
    plot_over_phones(t, {"a": np.full(5, 30.0) + np.arange(5)}, [], tmp_path / "px.png", "t", "px")
    lows = [a[0] for a in seen if len(a) == 2]
    assert lows[0] > 29.0 and lows[1] == 0.0
