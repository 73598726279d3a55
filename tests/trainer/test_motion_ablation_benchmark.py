"""benchmarks/motion_ablation.py on the prepared fixture clip: a few motion steps, its rows and their
known answers (the tracked row is the dataset's own mesh; a checkpoint is measured, not trained)."""

from __future__ import annotations

import importlib.util
import json

import numpy as np
import pytest

from media import REPO, SPEECH


@pytest.fixture(scope="module")
def ablation():
    spec = importlib.util.spec_from_file_location("motion_ablation", REPO / "benchmarks" / "motion_ablation.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _tracked_stats(ds):
    """The closure measures of the dataset's tracked mesh on its training frames, computed here."""
    from pdgs.eval.metrics import closure
    from pdgs.timebase import FPS

    lo, hi = int(ds.train_ids[0]), int(ds.train_ids[-1]) + 1
    pts = np.stack([ds.project(t) for t in range(lo, hi)])  # frame t's tracked mesh through its camera
    gap, width = closure.lip_measures(pts)
    return closure.closure_stats(gap, closure.window_intervals(ds.phone_intervals, lo / FPS, hi / FPS), FPS, width)


def test_rows_of_a_short_run(ablation, obama, tmp_path, capsys):
    from pdgs.trainer.prepare.dataset import load_dataset

    out = tmp_path / "results.json"
    assert ablation.main([str(obama), "--speech", str(SPEECH / "peter.flac"), "--steps", "3", "--per-file",
                          "--streams", "--out", str(out)]) == 0
    run = json.loads(out.read_text())["base"]
    rows = run["seeds"]["0"]["rows"]
    assert set(rows) == {"tracked", "train", "test", "new", "new_adapted", "new peter", "new_lip_stream",
                         "lip_stream peter"}
    assert set(run["seeds"]["0"]["final_terms"])  # it trained: the motion terms of its last steps
    # the tracked row is the dataset's mesh, measured as pdgs-eval measures a frame
    want = _tracked_stats(load_dataset(obama))
    for key in ("closure_rate", "median_segment_min", "open_vowel_gap"):
        got, ref = rows["tracked"][key], want[key]
        assert (got is None) == (not isinstance(ref, float))
        if got is not None:
            assert got == pytest.approx(ref, abs=1e-6)  # float32 residuals here, float64 there
    assert rows["new"]["n_segments"] == rows["new peter"]["n_segments"] > 0  # "Peter Piper picked ..."
    assert rows["test"]["lower_mm"] > 0 and rows["test"]["upper_mm"] > 0
    assert "base seed 0" in capsys.readouterr().out


def test_a_checkpoint_is_measured_not_trained(ablation, obama, tiny_bundle, tmp_path):
    run, _ = tiny_bundle
    out = tmp_path / "results.json"
    assert ablation.main([str(obama), "--no-base", "--checkpoint", str(run / "checkpoint.pt"), "--out",
                          str(out)]) == 0
    (measured,) = json.loads(out.read_text()).values()
    assert measured["seeds"]["0"]["final_terms"] == {}
    assert set(measured["seeds"]["0"]["rows"]) == {"tracked", "train", "test", "new", "new_adapted"}


def test_a_bad_variant_is_one_line(ablation):
    with pytest.raises(SystemExit, match="--variant 'x=motion.no_such_key=1'"):
        ablation.parse_variant("x=motion.no_such_key=1")
