"""The shared timebase: 16 kHz speech, 25 fps video, 640 samples a frame, defined once
(pdgs.timebase) and used by the features, the phoneme tokens and every wing."""

from __future__ import annotations

import ast

import numpy as np

from pdgs import timebase
from pdgs.features import mel

from media import REPO


def test_constants_agree():
    assert (timebase.SAMPLE_RATE, timebase.FPS, timebase.SAMPLES_PER_FRAME) == (16000, 25, 640)
    assert timebase.FRAME_SECONDS == 0.04
    assert mel.ROWS_PER_FRAME * mel.HOP == timebase.SAMPLES_PER_FRAME  # 4 feature rows of 10 ms
    assert mel.n_frames_for(timebase.SAMPLES_PER_FRAME) == 1 and mel.n_frames_for(641) == 2
    np.testing.assert_allclose(timebase.frame_times(3), [0.0, 0.04, 0.08])
    np.testing.assert_allclose(timebase.frame_times(2, centre=True), [0.02, 0.06])


def test_no_second_sample_rate_literal():
    """Nobody spells 16000 again: a literal sample rate in code (docstrings and comments aside)."""
    found = []
    for folder in ("pdgs", "trainer", "player", "eval", "benchmarks"):
        for path in sorted((REPO / folder).rglob("*.py")):
            if path == REPO / "pdgs" / "timebase.py":
                continue
            for node in ast.walk(ast.parse(path.read_text())):
                if isinstance(node, ast.Constant) and type(node.value) in (int, float) and node.value == 16000:
                    found.append(f"{path.relative_to(REPO)}:{node.lineno}")
    assert not found, "use pdgs.timebase.SAMPLE_RATE: " + ", ".join(found)
