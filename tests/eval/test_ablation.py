"""The ablation over seeds: --compare entries, each variant's mean and spread, and the verdict that a
difference is real only where it exceeds the seed spread (known answers)."""

from __future__ import annotations

from pathlib import Path

import pytest

from pdgs.errors import PdgsError
from pdgs.eval.ablation import EXCEEDS, WITHIN, exceeds, markdown, parse_compare, summarize, verdicts
from pdgs.eval.metrics.report import label
from pdgs.eval.metrics.result import NotComputed


def test_parse_compare_plain_runs_and_variants():
    assert parse_compare(["runs/gated", "runs/none/"]) == [("gated", "gated", Path("runs/gated")),
                                                          ("none", "none", Path("runs/none/"))]
    assert parse_compare(["gated=r/g0,r/g1", "none=r/n0"]) == [
        ("gated", "g0", Path("r/g0")), ("gated", "g1", Path("r/g1")), ("none", "n0", Path("r/n0"))]
    # Folder names that repeat (seed0 under two variants) are named by variant and position.
    assert [n for _, n, _ in parse_compare(["a=x/seed0,x/seed1", "b=y/seed0"])] == ["a-1", "a-2", "b-1"]
    for bad in ("=r/g0", "gated=", "gated=,"):
        with pytest.raises(PdgsError, match="VARIANT=RUN"):
            parse_compare([bad])


def _results():
    return {"g0": {"new_speech_pooled_closure": 0.80, "psnr_full": 26.8, "gate_std": 0.02},
            "g1": {"new_speech_pooled_closure": 0.90, "psnr_full": 26.9, "gate_std": 0.04},
            "c0": {"new_speech_pooled_closure": 0.50, "psnr_full": 26.85, "gate_std": NotComputed("no gate")},
            "c1": {"new_speech_pooled_closure": 0.55, "psnr_full": 26.95, "gate_std": NotComputed("no gate")},
            "one": {"new_speech_pooled_closure": 0.2}}


def test_summary_and_verdicts_known_answers():
    s = summarize(_results(), {"gated": ["g0", "g1"], "concat": ["c0", "c1"], "single": ["one"]})
    assert s["gated"]["new_speech_pooled_closure"] == {"mean": pytest.approx(0.85), "min": 0.8, "max": 0.9, "n": 2}
    assert "gate_std" not in s["concat"]  # NotComputed is left out, not averaged as a number
    assert "psnr_full" not in s["single"]
    found = {(f["variant"], f["key"]): f for f in verdicts(s)}
    closure = found[("concat", "new_speech_pooled_closure")]
    assert closure["difference"] == pytest.approx(-0.325) and closure["spread"] == pytest.approx(0.1)
    assert closure["verdict"] == EXCEEDS
    psnr = found[("concat", "psnr_full")]  # +0.05 dB against a 0.1 dB seed spread
    assert psnr["verdict"] == WITHIN
    assert not any(v == "single" for v, _ in found)  # one run: no spread, no verdict
    lines = "\n".join(markdown(s, list(found.values())))
    assert "| gated | 0.850 [0.800, 0.900] (2) |" in lines
    assert f"concat, {label('new_speech_pooled_closure')}: -0.325 ({EXCEEDS}, spread 0.100)" in lines


def test_a_tie_with_the_spread_is_within():
    # closure rates over 14 segments: the variant's seeds close 12 and 8 (spread 4/14), its mean 10/14
    # is 4/14 below gated's 14/14; in floats |difference| comes out 1 ulp above the spread
    results = {"g0": {"train_speech_closure_rate": 1.0}, "g1": {"train_speech_closure_rate": 1.0},
               "a0": {"train_speech_closure_rate": 12 / 14}, "a1": {"train_speech_closure_rate": 8 / 14}}
    s = summarize(results, {"gated": ["g0", "g1"], "audio-only": ["a0", "a1"]})
    (found,) = verdicts(s)
    assert abs(found["difference"]) > found["spread"]  # the rounding this guards against
    assert found["verdict"] == WITHIN
    assert exceeds(-5 / 14, 4 / 14) and not exceeds(0.05, 0.1)
