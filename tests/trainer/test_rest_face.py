"""trainer/rest_face.py: the speaker's pause face (mean tracked motion in short pauses of the
training frames) and the mask of what rests, on synthetic tracks with known answers; the export
writes both, and the motion model's gain per vertex, into tracks.npz; a bundle of before plays
without them."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from pdgs.bundle_format import file_entries
from pdgs.pauses import LONG_PAUSE_FRAMES, QUIET_FRAMES
from pdgs.player.bundle import load_bundle
from pdgs.timebase import SAMPLES_PER_FRAME
from pdgs.trainer import export, export_cli
from pdgs.trainer.prepare.dataset import load_dataset
from pdgs.trainer.prepare.topology import EYELIDS, N_MESH
from pdgs.trainer.rest_face import (
    EDGE_FRAMES,
    MIN_FRAMES,
    UPPER_FACE_GAIN,
    motion_gain_of,
    motion_mean_of,
    pause_face_of,
    pause_frames,
    rest_mask_of,
    silence_face_of,
)


def _audio(quiet_ranges, n_frames):
    """A tone with silence on the [start, end) frame ranges."""
    a = (0.1 * np.sin(np.arange(n_frames * SAMPLES_PER_FRAME) * 0.3)).astype(np.float32)
    for s, e in quiet_ranges:
        a[s * SAMPLES_PER_FRAME:e * SAMPLES_PER_FRAME] = 0
    return a


def test_pause_face_is_the_mean_motion_inside_short_pauses_of_the_training_frames():
    n, v = 300, 6
    short, long_, outside = (40, 65), (100, 100 + LONG_PAUSE_FRAMES + 5), (250, 275)
    audio = _audio([short, long_, outside], n)
    res = np.zeros((n, v, 3), np.float32)
    inner = slice(short[0] + EDGE_FRAMES, short[1] - EDGE_FRAMES)
    res[inner] = 2.0  # the held pause face
    res[short[0]:inner.start] = res[inner.stop:short[1]] = 7.0  # still closing, already opening: left out
    res[long_[0]:long_[1]] = -5.0  # a long silence: the closed neutral's business, not the pause face's
    res[outside[0]:outside[1]] = 9.0  # not a training frame
    train = np.arange(0, 230)
    sel = pause_frames(audio, n, train)
    np.testing.assert_array_equal(sel, np.arange(inner.start, inner.stop))
    face, info = pause_face_of(res, audio, train)
    assert face.dtype == np.float32 and face.shape == (v, 3) and info["frames"] == len(sel)
    np.testing.assert_array_equal(face, 2.0)
    # too few pause frames (a pause of QUIET_FRAMES leaves QUIET_FRAMES - 2 EDGE_FRAMES < MIN_FRAMES): none
    assert QUIET_FRAMES - 2 * EDGE_FRAMES < MIN_FRAMES
    few = _audio([(40, 40 + QUIET_FRAMES)], n)
    face, info = pause_face_of(res + 1, few, train)
    assert info["frames"] == 0 and np.all(face == 0)


def test_silence_face_is_the_mean_motion_in_the_training_frames_silences_of_a_second():
    n, v = 200, 4
    res = np.zeros((n, v, 3), np.float32)
    # a 1.2 s silence at 1.0-2.2 s (rested frames 30-49), a 0.6 s one, one in the test frames
    intervals = [(0.0, 1.0, "AA"), (1.0, 2.2, "SIL"), (2.2, 3.0, "M"), (3.0, 3.6, "SIL"), (3.6, 6.0, "AA"),
                 (6.0, 7.4, "SP"), (7.4, 8.0, "AA")]
    res[30:50] = 3.0
    res[28:30] = res[50:52] = 8.0  # the ends of the silence: left out
    res[76:89] = -4.0  # the short silence: the pause face's, not this
    res[155:180] = 6.0  # a silence in the test frames
    face, info = silence_face_of(res, intervals, 25, np.arange(0, 140))
    assert face.dtype == np.float32 and face.shape == (v, 3) and info["frames"] == 20
    np.testing.assert_array_equal(face, 3.0)
    face, info = silence_face_of(res, intervals, 25, np.arange(40, 140))  # 10 frames of it: still enough
    assert info["frames"] == 10 and MIN_FRAMES <= 10
    face, info = silence_face_of(res, intervals[:2] + intervals[3:], 25, np.arange(45, 140))  # 5: too few
    assert face is None and info["frames"] == 0


def test_rest_mask_covers_the_lower_face_and_spares_the_eyes(obama):
    ds = load_dataset(obama)
    mask = rest_mask_of(ds.neutral)
    assert mask.dtype == np.float32 and mask.shape == (len(ds.neutral),)
    assert np.all(mask[np.asarray(ds.articulation_ids)] == 1)  # lips, jaw, chin: what articulates rests
    assert np.all(mask[[i for lid in EYELIDS for i in lid]] == 0) and np.all(mask[N_MESH:] == 0)
    y = np.asarray(ds.neutral)[:N_MESH, 1]
    order = np.argsort(y)  # downwards: the mask never falls
    assert np.all(np.diff(mask[:N_MESH][order]) >= 0)
    assert 0 < ((mask > 0) & (mask < 1)).sum()  # a band, not a seam


def test_motion_gain_is_whole_where_the_face_rests_and_the_gain_above():
    """motion_gain_of: 1 where rest_mask is 1 (the articulation region), the upper face gain where
    it is 0 (eyes, brows), linear between; a gain outside [0, 1] is refused."""
    mask = np.array([0.0, 0.5, 1.0, 0.25], np.float32)
    np.testing.assert_allclose(motion_gain_of(mask, 0.5), [0.5, 0.75, 1.0, 0.625])
    np.testing.assert_allclose(motion_gain_of(mask, 1.0), 1.0)
    np.testing.assert_allclose(motion_gain_of(mask, 0.0), mask)
    assert motion_gain_of(mask).dtype == np.float32 and 0 < UPPER_FACE_GAIN < 1
    with pytest.raises(ValueError, match=r"\[0, 1\]"):
        motion_gain_of(mask, 1.5)
    res = np.zeros((6, 2, 3), np.float32)
    res[:, 0, 1] = np.arange(6)  # vertex 0 moves down by the frame index
    np.testing.assert_allclose(motion_mean_of(res, np.array([1, 2, 3])), [[0, 2, 0], [0, 0, 0]])


def test_export_writes_the_rest_and_a_bundle_of_before_plays_without_it(tiny_bundle, obama, tmp_path,
                                                                        monkeypatch):
    run, bundle = tiny_bundle
    ds = load_dataset(obama)
    with np.load(bundle / "tracks.npz") as z:
        tracks = {k: z[k] for k in z}
    want, _ = pause_face_of(ds.residuals, ds.audio(), ds.train_ids)
    np.testing.assert_array_equal(tracks["rest_face"], want)
    np.testing.assert_array_equal(tracks["rest_mask"], rest_mask_of(ds.neutral))
    np.testing.assert_array_equal(tracks["motion_gain"], motion_gain_of(rest_mask_of(ds.neutral)))
    assert tracks["motion_gain"].min() == UPPER_FACE_GAIN and tracks["motion_gain"].max() == 1
    np.testing.assert_allclose(tracks["motion_mean"], np.asarray(ds.residuals)[ds.train_ids].mean(0), atol=1e-7)
    silence, _ = silence_face_of(ds.residuals, ds.phone_intervals, ds.fps, ds.train_ids)
    assert silence is None and "silence_face" not in tracks  # this clip has no training silence of a second

    old = tmp_path / "old"
    shutil.copytree(bundle, old)
    extras = ("rest_face", "rest_mask", "motion_gain", "motion_mean")  # what a bundle of before lacks
    np.savez(old / "tracks.npz", **{k: v for k, v in tracks.items() if k not in extras})
    manifest = json.loads((old / "bundle.json").read_text())
    manifest["files"] = file_entries(old)
    (old / "bundle.json").write_text(json.dumps(manifest))
    assert np.all(load_bundle(old).rest_mask == 1) and np.all(load_bundle(old).motion_gain == 1)  # of before

    # a clip with silences of a second: the export writes their face, the player reads it
    quiet = np.full((load_bundle(bundle).num_vertices, 3), 2e-3, np.float32)
    monkeypatch.setattr(export, "silence_face_of", lambda *a: (quiet, {"frames": 20}))
    b = load_bundle(export.export_bundle(run, tmp_path / "quiet", upper_face_gain=0.25))
    np.testing.assert_array_equal(b.silence_face, quiet)
    np.testing.assert_array_equal(b.motion_gain, motion_gain_of(rest_mask_of(ds.neutral), 0.25))


def test_export_refuses_a_gain_outside_0_1_in_one_line(tiny_bundle, tmp_path, capsys):
    out = tmp_path / "b"
    assert export_cli.main([str(tiny_bundle[0]), "--out", str(out), "--upper-face-gain", "1.5"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--upper-face-gain must lie in [0, 1]" in err[0], err
    assert not out.exists()
