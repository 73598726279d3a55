"""eval/metrics/gate_classes.py and pdgs-eval's new-speech gate: the LFM gate per phone class, known answers."""

from __future__ import annotations

import numpy as np
import pytest

from pdgs.eval.evaluate import new_speech_gate
from pdgs.eval.metrics.gate_classes import GATE_CLASSES, gate_by_class
from pdgs.eval.metrics.result import NotComputed
from pdgs.phonemes import phone_to_id


def test_gate_by_class_known_answers():
    tok = np.array([phone_to_id(p) for p in ("SIL", "P", "AA", "F", "M", "AA", "SIL", "T")])
    gate = np.array([0.5, 0.9, 0.6, 0.2, 0.7, 0.8, 0.3, 0.4])
    got = gate_by_class(gate, tok)
    assert set(got) == {"mean", "std", *GATE_CLASSES}
    assert got["bilabial"] == pytest.approx(0.8) and got["labiodental"] == pytest.approx(0.2)
    assert got["open_vowel"] == pytest.approx(0.7) and got["silence"] == pytest.approx(0.4)
    assert got["rounded"] is None  # no /uw ow w/ frame
    assert got["mean"] == pytest.approx(gate.mean()) and got["std"] == pytest.approx(gate.std())
    with pytest.raises(ValueError, match="same length"):
        gate_by_class(gate[:-1], tok)


def test_new_speech_gate_pools_the_rows_by_their_intervals():
    rows = [{"gate": np.array([0.9, 0.9, 0.1, 0.1]), "intervals": [(0.0, 0.08, "M"), (0.08, 0.16, "F")]},
            {"gate": np.array([0.5, 0.5]), "intervals": [(0.0, 0.08, "sil")]}]
    got = new_speech_gate(rows, "gated")
    assert got["new_speech_gate_bilabial"] == pytest.approx(0.9)
    assert got["new_speech_gate_labiodental"] == pytest.approx(0.1)
    assert got["new_speech_gate_silence"] == pytest.approx(0.5)
    assert isinstance(got["new_speech_gate_rounded"], NotComputed)
    assert got["new_speech_gate_std"] == pytest.approx(np.std([0.9, 0.9, 0.1, 0.1, 0.5, 0.5]))
    assert all(isinstance(v, NotComputed) for v in new_speech_gate(rows, "concat").values())
