"""pdgs-eval end to end on a tiny trained run: the report's files exist and parse, the no-motion
baseline is measured beside the avatar, and --compare makes one table."""

from __future__ import annotations

import json

import numpy as np
import pytest

from pdgs.eval.evaluate import main
from pdgs.eval.metrics import lmd_track, psnr_track
from pdgs.eval.metrics.report import read_metrics
from pdgs.trainer.train import Trainer

from media import FACE_VIDEO_30FPS, SPEECH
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
    for name in ("metrics.json", "report.md", "side_by_side.mp4", "gate.png", "lmd.png", "lmd_frames.json",
                 "psnr.png", "psnr_frames.json"):
        assert (out / name).is_file(), name
    frames, per_frame = lmd_track.read_lmd_track(out / "lmd_frames.json")
    assert len(frames) == 7 and "mediapipe lips" in per_frame and np.isfinite(per_frame["mediapipe lips"]).any()
    metrics, compare = read_metrics(out / "metrics.json")
    assert compare is None and metrics["frames"] == 7
    for key in ("psnr_full", "psnr_face", "ssim_full", "ssim_face", "lmd_mediapipe", "static_opening_mae",
                "model_bytes", "player_fps"):
        assert isinstance(metrics[key], (int, float)), key
    assert 5 < metrics["psnr_full"] < 60
    assert "not_computed" in json.loads((out / "metrics.json").read_text())["metrics"]["sync_conf"]
    assert "PSNR full frame" in (out / "report.md").read_text()
    assert "## LMD per frame" in (out / "report.md").read_text()
    frames, face = psnr_track.read_psnr_track(out / "psnr_frames.json")
    assert len(frames) == 7 and set(face) == {psnr_track.MODEL, psnr_track.TRACKED}
    assert face[psnr_track.MODEL].mean() == pytest.approx(metrics["psnr_face"], abs=1e-3)  # the mean of the track
    assert face[psnr_track.TRACKED].mean() == pytest.approx(metrics["tracked_psnr_face"], abs=1e-3)
    assert "## Face PSNR per frame" in (out / "report.md").read_text()


def test_the_tracked_motion_scores_render_the_datasets_deformation(two_runs, obama, tmp_path, monkeypatch):
    """tracked_psnr_*: the test frames with the dataset's tracked residuals. A motion model that
    returns exactly those residuals scores the same as them; the tiny run's own model does not."""
    from pdgs.player.motion import MotionModel
    from pdgs.trainer.prepare.dataset import load_dataset

    ds = load_dataset(obama)
    ids = np.asarray(ds.test_ids)
    out = tmp_path / "own"
    assert main([str(two_runs / "gated"), str(obama), "--out", str(out), "--no-video", "--no-ladder"]) == 0
    own, _ = read_metrics(out / "metrics.json")
    for key in ("tracked_psnr_full", "tracked_psnr_face", "tracked_psnr_mouth", "tracked_ssim_full",
                "tracked_error_share_torso", "error_share_mouth", "error_share_edge", "psnr_eyes",
                "tracked_psnr_eyes", "error_share_eyes", "tracked_lmd_mediapipe", "psnr_face_tracked_upper",
                "psnr_face_tracked_lower"):
        assert isinstance(own[key], float), key
    assert own["tracked_psnr_mouth"] != own["psnr_mouth"]
    # Each half tracked moves the face crop off the model's; both halves differ from each other.
    assert len({own["psnr_face"], own["psnr_face_tracked_upper"], own["psnr_face_tracked_lower"]}) == 3
    assert all(0.0 < own[f"{p}error_share_{r}"] < 1.0 for p in ("", "tracked_")
               for r in ("mouth", "torso", "edge", "eyes"))

    def tracked_run(self, features, *args, **kwargs):  # the split with the model's context around it
        lo, hi = max(0, int(ids[0]) - self.history), min(ds.n_frames, int(ids[-1]) + 1 + self.lookahead)
        assert len(features) == hi - lo > len(ids)
        np.testing.assert_array_equal(features, np.asarray(ds.features)[lo:hi])
        return np.asarray(ds.residuals, np.float32)[lo:hi], np.full(hi - lo, 0.5, np.float32)

    monkeypatch.setattr(MotionModel, "run", tracked_run)
    out = tmp_path / "tracked"
    assert main([str(two_runs / "gated"), str(obama), "--out", str(out), "--no-video", "--no-ladder"]) == 0
    same, _ = read_metrics(out / "metrics.json")
    dlib = ("lmd_dlib",) if isinstance(same["lmd_dlib"], float) else ()
    for key in ("psnr_full", "psnr_face", "psnr_mouth", "psnr_eyes", "ssim_full", "error_share_torso", "lmd_mediapipe",
                *dlib):
        assert same[f"tracked_{key}"] == pytest.approx(same[key], abs=1e-9), key
    for part in ("upper", "lower"):  # a half of the tracked motion in place of the same motion: no change
        assert same[f"psnr_face_tracked_{part}"] == pytest.approx(same["psnr_face"], abs=1e-9), part
    _, face = psnr_track.read_psnr_track(out / "psnr_frames.json")  # frame by frame too: the model loses 0 dB
    np.testing.assert_allclose(face[psnr_track.MODEL], face[psnr_track.TRACKED], atol=1e-3)
    note = json.loads((out / "psnr_frames.json").read_text())["motion_loss_worst_window"]
    assert ": 0.00 dB, the other frames" in note  # a 7-frame split is its own window: no other frames


def test_compare_table(two_runs, obama, tmp_path):
    out = tmp_path / "ablation"
    assert main([str(obama), "--compare", str(two_runs / "gated"), str(two_runs / "none"), "--out", str(out),
                 "--no-video"]) == 0
    _, compare = read_metrics(out / "metrics.json")
    assert set(compare) == {"gated", "none"}
    table = (out / "report.md").read_text()
    assert "| gated |" in table and "| none |" in table
    assert (out / "gated" / "gate.png").is_file()


def test_compare_variants_over_seeds(two_runs, obama, tmp_path):
    out = tmp_path / "seeds"
    gated, none = str(two_runs / "gated"), str(two_runs / "none")
    assert main([str(obama), "--compare", f"gated={gated},{gated}", f"none={none},{none}", "--out", str(out),
                 "--no-video", "--no-ladder"]) == 0
    doc = json.loads((out / "metrics.json").read_text())
    assert set(doc["compare"]) == {"gated-1", "gated-2", "none-1", "none-2"}
    assert doc["ablation"]["runs"] == {"gated": ["gated-1", "gated-2"], "none": ["none-1", "none-2"]}
    psnr = doc["ablation"]["variants"]["gated"]["psnr_full"]
    assert psnr["n"] == 2 and psnr["min"] == psnr["max"] == doc["compare"]["gated-1"]["psnr_full"]
    assert "gate_std" in doc["ablation"]["variants"]["gated"] and "gate_std" not in doc["ablation"]["variants"]["none"]
    assert "## Ablation over seeds" in (out / "report.md").read_text()
    # --reuse reads the runs' reports instead of measuring again: an edited one shows in the summary.
    sub = json.loads((out / "none-2" / "metrics.json").read_text())
    sub["metrics"]["psnr_full"] = 99.0
    (out / "none-2" / "metrics.json").write_text(json.dumps(sub))
    assert main([str(obama), "--compare", f"gated={gated},{gated}", f"none={none},{none}", "--out", str(out),
                 "--no-video", "--no-ladder", "--reuse"]) == 0
    doc = json.loads((out / "metrics.json").read_text())
    assert doc["ablation"]["variants"]["none"]["psnr_full"]["max"] == 99.0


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


LADDER_ROWS = ["real frames", "tracked landmarks", "render, tracked deformation", "model, test split",
               "model, training speech"]


def _check_stats(row):
    from pdgs.eval.metrics.result import NotComputed

    for key in ("closure_rate", "median_segment_min", "rest_gap", "open_vowel_gap", "rounding_ratio"):
        v = row[key]  # a 64 px avatar after 8 steps may show no face to mediapipe: then it says why
        assert isinstance(v, NotComputed) or (v >= 0 and (key != "closure_rate" or v <= 1)), (row["row"], key)
    assert isinstance(row["n_segments"], int)


def _check_sheet(path, rows: int):
    """A mouth crop sheet (eval/metrics/mouth_crops.py): a PNG of whole tile rows, at least `rows`."""
    import cv2

    from pdgs.eval.metrics import mouth_crops as mc

    img = cv2.imread(str(path))
    assert img is not None, f"{path} missing or unreadable"
    n, rest = divmod(img.shape[0] - mc.HEADER_H, mc.TILE_H)
    assert rest == 0 and n >= rows and img.shape[1] >= mc.LABEL_W + mc.TILE_W


def test_the_closure_ladder_is_in_the_report(two_runs, obama, tmp_path):
    from pdgs.eval.metrics.report import read_ladder

    out = tmp_path / "ladder"
    video = FACE_VIDEO_30FPS  # the source the `obama` dataset was prepared from
    assert main([str(two_runs / "gated"), str(obama), "--out", str(out), "--no-video", "--ladder-seconds", "2",
                 "--source-video", str(video)]) == 0
    rows = read_ladder(out / "metrics.json")
    assert [r["row"] for r in rows] == ["real video"] + LADDER_ROWS
    by = {r["row"]: r for r in rows}
    assert by["real video"]["frames"] == 60 and "30 fps" in by["real video"]["scope"]  # 2 s at its own rate
    assert by["real frames"]["frames"] == 50 and by["model, test split"]["frames"] == 7
    assert by["model, training speech"]["frames"] == 50  # the first 2 s of the training split
    for r in rows:
        _check_stats(r)
    # the real frames are mediapipe on the dataset's frames: the speaker opens on vowels
    assert by["real frames"]["open_vowel_gap"] > 0.02
    assert by["tracked landmarks"]["real"] == by["real frames"]["real"]
    md = (out / "report.md").read_text()
    assert "## Closure ladder" in md and "| tracked landmarks | 50 |" in md
    _check_sheet(out / "mouths.png", rows=2)  # at least the real frames and the tracked render
    assert "![mouths.png](mouths.png)" in md and not (out / "mouths_speech.png").exists()  # no --speech
    metrics, _ = read_metrics(out / "metrics.json")
    assert "closure_rate" in metrics and "closure_rate_real" in metrics
    assert main([str(two_runs / "gated"), str(obama), "--out", str(tmp_path / "n"), "--no-video",
                 "--no-ladder"]) == 0
    assert read_ladder(tmp_path / "n" / "metrics.json") == []


def test_new_speech_rows_use_the_transcript_beside_it(tiny_bundle, obama, tmp_path):
    from pdgs.eval.metrics.report import read_ladder

    speech = SPEECH / "peter.flac"
    out = tmp_path / "speech"
    assert main([str(tiny_bundle[1]), str(obama), "--out", str(out), "--no-video", "--ladder-seconds", "1",
                 "--speech", str(speech)]) == 0
    rows = read_ladder(out / "metrics.json")
    assert [r["row"] for r in rows] == LADDER_ROWS + ["speech peter.flac"]
    sp = rows[-1]
    from pdgs.player.speech import load_speech_audio

    assert "forced_alignment" in sp["scope"] and sp["frames"] == -(-load_speech_audio(speech).size // 640)
    _check_stats(sp)
    _check_sheet(out / "mouths_speech.png", rows=1)  # "Peter Piper picked": its /p/ segments
    assert "![mouths_speech.png](mouths_speech.png)" in (out / "report.md").read_text()
    assert sp["real"] == rows[0]["real"]  # beside the real speaker's own values over the clip
    assert (out / "gate_speech_peter.png").is_file()
    m = json.loads((out / "metrics.json").read_text())["metrics"]
    assert 0 <= m["new_speech_gate_bilabial"] <= 1 and m["new_speech_gate_std"] >= 0  # "Peter Piper picked"
    assert "LFM gate on /p b m/, new speech" in (out / "report.md").read_text()


def test_speech_arguments_are_checked(obama, tmp_path, capsys):
    speech = str(SPEECH / "peter.flac")
    base = [str(tmp_path / "none"), str(obama), "--out", str(tmp_path / "r")]
    assert main(base + ["--speech", speech, "--speech", speech, "--transcript", speech + ".txt"]) == 2
    assert "2 --speech but 1 --transcript" in capsys.readouterr().err
    assert main(base + ["--speech", str(tmp_path / "missing.wav")]) == 2
    assert "speech file not found" in capsys.readouterr().err
    assert not (tmp_path / "r").exists()


def test_the_phoneme_grid(tiny_bundle, tmp_path):
    import cv2

    from pdgs.eval.grid import CELL, COLUMNS, HEADER_H, LABEL_W

    speech = SPEECH / "mother.flac"
    png = tmp_path / "grid.png"
    assert main(["--grid", str(tiny_bundle[1]), str(tiny_bundle[1]), "--speech", str(speech), "--out", str(png)]) == 0
    img = cv2.imread(str(png))
    assert img.shape == (HEADER_H + 2 * CELL, LABEL_W + len(COLUMNS) * CELL, 3)
    cells = img[HEADER_H:, LABEL_W:]
    assert cells.std() > 5  # rendered avatars, not blank cells
    np.testing.assert_array_equal(cells[:CELL], cells[CELL:])  # the same avatar twice: the same row
    assert main(["--grid", str(tmp_path), "--speech", str(speech), "--out", str(png)]) == 2
