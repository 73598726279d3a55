"""The closure ladder's and the phoneme grid's pure parts: windows of the phone track, the report's
ladder table and its JSON round trip, the grid's frame picks and layout (no media needed)."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest

from pdgs.errors import PdgsError
from pdgs.eval.grid import CELL, COLUMNS, HEADER_H, LABEL_W, compose, pick_across, pick_frames
from pdgs.eval.ladder import LadderRow, ladder_summary, speech_pairs, stats_on, window_intervals
from pdgs.eval.metrics.report import DESCRIPTIONS, read_ladder, write_report
from pdgs.eval.metrics.result import NotComputed


def test_window_intervals_clip_and_shift():
    iv = [(0.0, 1.0, "SIL"), (1.0, 1.5, "P"), (1.5, 3.0, "AA")]
    assert window_intervals(iv, 1.2, 2.0) == [(0.0, pytest.approx(0.3), "P"), (pytest.approx(0.3), 0.8, "AA")]
    assert window_intervals(iv, 5.0, 6.0) == []


def test_stats_on_a_window_see_the_clip_track_shifted():
    gap = np.full(100, 0.2)
    gap[52] = 0.0  # frame 52 of the clip: 2.08-2.12 s
    iv = [(0.0, 2.08, "AA"), (2.08, 2.12, "B"), (2.12, 4.0, "AA")]
    assert stats_on(gap[40:80], None, iv, 40)["closure_rate"] == 1.0
    assert stats_on(gap[40:80], None, iv, 41)["closure_rate"] == 1.0  # one frame off: inside the margin
    assert stats_on(gap[40:80], None, iv, 42)["closure_rate"] == 0.0  # two frames off: missed


def _row(name, rate, real_rate):
    stats = {"closure_rate": rate, "n_segments": 4, "median_segment_min": 0.05, "rest_gap": NotComputed("no pause"),
             "open_vowel_gap": 0.15, "rounding_ratio": 0.9, "lip_jitter": 0.02, "upper_face_motion": 1.5}
    return LadderRow(name, "frames 0-9", 10, stats, {**stats, "closure_rate": real_rate})


def test_ladder_in_report_round_trips(tmp_path):
    rows = [_row("real frames", 0.75, 0.75), _row("model, test split", 0.25, 0.5), _row("speech a.wav", 0.5, 0.75)]
    write_report(tmp_path, {"psnr_full": 30.0}, ladder=rows)
    doc = json.loads((tmp_path / "metrics.json").read_text())
    assert doc["ladder"][1]["rest_gap"] == {"not_computed": "no pause"}
    back = read_ladder(tmp_path / "metrics.json")
    assert back == [r.to_dict() for r in rows]
    md = (tmp_path / "report.md").read_text()
    assert "| model, test split | 10 | 4 | 0.250 [0.500] |" in md
    assert "[1] not computed: no pause" in md
    s = ladder_summary(rows)
    assert s["closure_rate"] == 0.25 and s["closure_rate_real"] == 0.5 and s["new_speech_closure_rate"] == 0.5
    assert not set(s) - set(DESCRIPTIONS)  # every summary key has its name and definition in the report


def test_a_report_of_before_the_lip_jitter_still_reads(tmp_path):
    old = _row("speech a.wav", 0.5, 0.75)
    del old.stats["lip_jitter"], old.real["lip_jitter"]
    write_report(tmp_path, {"psnr_full": 30.0}, ladder=[old])
    assert "not measured (the report is older than this column)" in (tmp_path / "report.md").read_text()
    assert isinstance(ladder_summary([old])["new_speech_lip_jitter"], NotComputed)
    del old.stats["upper_face_motion"], old.real["upper_face_motion"]
    assert isinstance(ladder_summary([old])["new_speech_upper_face_vs_real"], NotComputed)


def test_summary_pools_new_speech_by_segments():
    a, b = _row("speech a.wav", 1.0, 1.0), _row("speech b.wav", 0.5, 1.0)
    b.stats.update(n_segments=12, median_segment_min=0.09, open_vowel_gap=NotComputed("no vowel"))
    empty = _row("speech c.wav", NotComputed("no /p b m/"), 1.0)
    empty.stats.update(n_segments=0, median_segment_min=NotComputed("no /p b m/"))
    s = ladder_summary([_row("model, training speech", 0.75, 0.75), a, b, empty])
    assert s["train_speech_closure_rate"] == 0.75
    assert s["new_speech_closure_rate"] == 0.75  # the mean of 1.0 and 0.5
    assert s["new_speech_pooled_closure"] == pytest.approx((4 + 6) / 16)  # 4 of 4 and 6 of 12
    assert s["new_speech_segments"] == 16
    assert s["new_speech_median_segment_min"] == pytest.approx(0.07)  # median of 0.05 and 0.09
    assert s["new_speech_open_vowel_gap"] == 0.15
    assert s["new_speech_lip_jitter"] == 0.02
    b.stats["upper_face_motion"] = 4.5  # moved 3x the speaker's own 1.5 mm on b, as much on a
    s = ladder_summary([a, b])
    assert s["new_speech_upper_face_motion"] == pytest.approx(3.0)
    assert s["new_speech_upper_face_vs_real"] == pytest.approx(2.0)
    assert isinstance(ladder_summary([empty])["new_speech_pooled_closure"], NotComputed)


def test_speech_is_prepared_once_per_file_version(tmp_path, monkeypatch):
    from pdgs.eval import ladder

    calls = []
    monkeypatch.setattr(ladder, "_speech_inputs", lambda sp, tr: calls.append((sp, tr)) or len(calls))
    monkeypatch.setattr(ladder, "_MEMO", {})
    wav, txt = tmp_path / "a.wav", tmp_path / "a.txt"
    wav.write_bytes(b"x")
    txt.write_text("hello")
    assert ladder.speech_inputs(wav, txt) == ladder.speech_inputs(wav, txt) == 1  # --compare's second run
    assert ladder.speech_inputs(wav, None) == 2  # without the transcript: aligned otherwise
    os.utime(txt, ns=(1, 1))  # an edited transcript is aligned again
    assert ladder.speech_inputs(wav, txt) == 3 and len(calls) == 3


def test_speech_pairs(tmp_path):
    a, b = tmp_path / "a.wav", tmp_path / "b.wav"
    a.write_bytes(b"x")
    b.write_bytes(b"x")
    (tmp_path / "a.txt").write_text("hello")
    assert speech_pairs([a, b], None) == [(a, tmp_path / "a.txt"), (b, None)]
    assert speech_pairs([a], [tmp_path / "a.txt"]) == [(a, tmp_path / "a.txt")]
    with pytest.raises(PdgsError, match="2 --speech but 1 --transcript"):
        speech_pairs([a, b], [tmp_path / "a.txt"])
    with pytest.raises(PdgsError, match="transcript not found"):
        speech_pairs([b], [tmp_path / "b.txt"])
    assert speech_pairs(None, None) == []


def test_grid_picks_the_longest_interval_centre():
    iv = [(0.0, 0.5, "SIL"), (0.5, 0.6, "P"), (0.6, 0.8, "AA1"), (0.8, 1.0, "P"), (1.0, 1.3, "SP"),
          (1.3, 1.4, "M"), (1.4, 3.0, "SIL")]
    p = pick_frames(iv, 75)
    assert p["P"] == (22, pytest.approx(0.9))  # the longer /p/ [0.8, 1.0): centre 0.9 s, frame 22
    assert p["AA"] == (17, pytest.approx(0.7))
    assert p["SIL"] == (28, pytest.approx(1.15))  # the pause inside, not the longer one at the end
    assert p["F"] is None and p["UW"] is None
    assert pick_frames([(0.0, 2.0, "SIL")], 10)["SIL"] == (9, 1.0)  # only an edge silence; clipped to the track


def test_grid_takes_each_phone_from_the_first_utterance_that_has_it():
    a = [(0.0, 0.5, "SIL"), (0.5, 0.6, "P"), (0.6, 1.0, "AA")]
    b = [(0.0, 0.2, "F"), (0.2, 0.4, "P"), (0.4, 1.0, "UW")]
    p = pick_across([(a, 25), (b, 25)])
    assert p["P"] == (0, 13, pytest.approx(0.55)) and p["F"] == (1, 2, pytest.approx(0.1))
    assert p["UW"][0] == 1 and p["SIL"][0] == 0 and p["M"] is None


def test_grid_layout():
    red = np.zeros((CELL, CELL, 3), np.uint8)
    red[..., 0] = 255
    captions = {p: "0.00 s" for p, _ in COLUMNS}
    captions["F"] = None
    img = compose([("one", {"P": red}), ("two", {})], captions)
    assert img.shape == (HEADER_H + 2 * CELL, LABEL_W + len(COLUMNS) * CELL, 3)
    np.testing.assert_array_equal(img[HEADER_H:HEADER_H + CELL, LABEL_W:LABEL_W + CELL], red)
    empty = img[HEADER_H + CELL + 2:HEADER_H + 2 * CELL - 2, LABEL_W + 2:LABEL_W + 20]
    assert (empty == 200).all()  # a missing cell is grey
    assert (img[:HEADER_H, LABEL_W:] < 128).any()  # header text was drawn
