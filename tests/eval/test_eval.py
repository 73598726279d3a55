"""pdgs-eval end to end on a tiny trained run: the report's files exist and parse, the no-motion
baseline is measured beside the avatar, and --compare makes one table."""

from __future__ import annotations

import json

import pytest

from pdgs.eval.evaluate import main
from pdgs.eval.metrics.report import read_metrics
from pdgs.trainer.train import Trainer

from tiny_config import tiny


@pytest.fixture(scope="module")
def two_runs(obama, tmp_path_factory):
    root = tmp_path_factory.mktemp("eval")
    for fusion in ("gated", "none"):
        Trainer(obama, root / fusion, tiny(canonical=3, joint=3, fusion=fusion), progress=False).run()
    return root


def test_report_files(two_runs, obama, tmp_path):
    out = tmp_path / "report"
    assert main([str(two_runs / "gated"), str(obama), "--out", str(out)]) == 0
    for name in ("metrics.json", "report.md", "side_by_side.mp4", "gate.png"):
        assert (out / name).is_file(), name
    metrics, compare = read_metrics(out / "metrics.json")
    assert compare is None and metrics["frames"] == 7
    for key in ("psnr_full", "psnr_face", "ssim_full", "ssim_face", "lmd_mediapipe", "static_opening_mae",
                "model_bytes", "player_fps"):
        assert isinstance(metrics[key], (int, float)), key
    assert 5 < metrics["psnr_full"] < 60
    assert "not_computed" in json.loads((out / "metrics.json").read_text())["metrics"]["sync_conf"]
    assert "PSNR full frame" in (out / "report.md").read_text()


def test_compare_table(two_runs, obama, tmp_path):
    out = tmp_path / "ablation"
    assert main([str(obama), "--compare", str(two_runs / "gated"), str(two_runs / "none"), "--out", str(out),
                 "--no-video"]) == 0
    _, compare = read_metrics(out / "metrics.json")
    assert set(compare) == {"gated", "none"}
    table = (out / "report.md").read_text()
    assert "| gated |" in table and "| none |" in table
    assert (out / "gated" / "gate.png").is_file()


def test_a_bundle_measures_like_its_run(two_runs, obama, tmp_path):
    from pdgs.trainer.export import export_bundle

    bundle = export_bundle(two_runs / "gated", tmp_path / "bundle")
    assert main([str(bundle), str(obama), "--out", str(tmp_path / "b"), "--no-video"]) == 0
    assert main([str(two_runs / "gated"), str(obama), "--out", str(tmp_path / "r"), "--no-video"]) == 0
    from_bundle, _ = read_metrics(tmp_path / "b" / "metrics.json")
    from_run, _ = read_metrics(tmp_path / "r" / "metrics.json")
    assert from_bundle["psnr_full"] == pytest.approx(from_run["psnr_full"], abs=1e-6)


def test_errors(obama, tmp_path, capsys):
    assert main([str(tmp_path / "missing"), str(obama), "--out", str(tmp_path / "r")]) == 2
    assert "pdgs-eval: error:" in capsys.readouterr().err


def test_new_speech_articulation_is_measured_or_says_why(tiny_bundle, shared_data):
    from pdgs.eval.evaluate import novel_speech_articulation
    from pdgs.eval.metrics.result import NotComputed

    speech = shared_data / "speech" / "lj001_0002.flac"
    m = novel_speech_articulation(tiny_bundle[1], speech, speech.with_suffix(".txt"))
    assert set(m) == {"novel_bilabial_gap", "novel_vowel_gap", "novel_gap_ratio"}
    for v in m.values():  # a 64 px avatar after 8 steps may show no face to mediapipe: then it says so
        assert isinstance(v, NotComputed) or v >= 0
