"""LMD known answers; mediapipe lips and the dlib mouth on the frames of a face: the committed rendered
clip, and a real HDTF clip where ../shared/data is present."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from pdgs.errors import PdgsError
from pdgs.eval.metrics import landmarks as lm
from pdgs.eval.metrics.landmarks import MP_LIPS, DlibMouth, MediapipeLips, dlib_unavailable, lmd
from pdgs.eval.metrics.result import NotComputed

from media import FACE_VIDEO, SHARED, needs_shared

CLIPS = [FACE_VIDEO, pytest.param(SHARED / "video" / "hdtf_katiehill_8s.mp4", marks=needs_shared, id="hdtf")]


def read_frames(path, n: int, step: int = 1) -> list[np.ndarray]:
    """The first n frames (every step-th) of a video as RGB uint8 [H, W, 3]."""
    cap = cv2.VideoCapture(str(path))
    out = []
    try:
        i = 0
        while len(out) < n:
            ok, bgr = cap.read()
            if not ok:
                break
            if i % step == 0:
                out.append(np.ascontiguousarray(bgr[:, :, ::-1]))
            i += 1
    finally:
        cap.release()
    assert out, f"no frames decoded from {path}"
    return out


def _mouth(t=4, p=20, seed=0):
    return np.random.default_rng(seed).uniform(200, 300, (t, p, 2))


def test_lmd_identical_is_zero():
    m = _mouth()
    assert lmd(m, m) == 0.0


def test_lmd_ignores_translation_but_not_partial_moves():
    m = _mouth()
    assert lmd(m + [5.0, -3.0], m) == pytest.approx(0.0, abs=1e-9)
    assert lmd(m + [5.0, -3.0], m, center=False) == pytest.approx(np.hypot(5, 3))
    # move 5 of the 20 points by (4, 0): after centring each moved point is off by (3, 0) and the
    # others by (-1, 0) -> mean distance (5 * 3 + 15 * 1) / 20 = 1.5 px
    moved = m.copy()
    moved[:, :5] += [4.0, 0.0]
    assert lmd(moved, m) == pytest.approx(1.5)


def test_lmd_of_scaled_points_known_answer():
    # a unit square (centred) scaled by 2: each corner is sqrt(0.5) from the centre, so sqrt(0.5) off
    sq = np.array([[[-1, -1], [1, -1], [1, 1], [-1, 1]]], float) * 0.5 + 100
    big = (sq - 100) * 2 + 300
    assert lmd(big, sq) == pytest.approx(np.sqrt(0.5))


def test_lmd_averages_over_frames_and_skips_missing():
    m = _mouth(t=3)
    pred = m.copy()
    pred[0, :10] += [2.0, 0.0]  # frame 0: centred, 10 points off by 1, 10 by 1 -> 1.0
    pred[2] = np.nan
    assert lmd(pred, m) == pytest.approx((1.0 + 0.0) / 2)
    assert isinstance(lmd(np.full_like(m, np.nan), m), NotComputed)
    with pytest.raises(ValueError):
        lmd(m[:, :10], m)


@pytest.mark.parametrize("clip", CLIPS, ids=lambda p: p.stem)
def test_mediapipe_lips_on_a_face_and_translated(clip):
    frame = read_frames(clip, 1)[0]
    shift = np.float32([[1, 0, 7], [0, 1, 0]])
    moved = cv2.warpAffine(frame, shift, frame.shape[1::-1], borderMode=cv2.BORDER_REPLICATE)
    with MediapipeLips(video=False) as lips:
        track = lips.track([frame, moved])
    assert track.points.shape == (2, len(MP_LIPS), 2) == (2, 40, 2)
    assert track.detected.all()
    a, b = track.points[:1], track.points[1:]
    d = (b - a).mean(axis=(0, 1))
    assert d[0] == pytest.approx(7.0, abs=1.0) and abs(d[1]) < 1.0
    assert lmd(b, a, center=False) == pytest.approx(7.0, abs=1.0)
    assert lmd(b, a) < 1.5  # the shape itself barely changes (static-mode jitter: ~1 px)
    # the lips lie in the lower middle of a centred face (HDTF framing)
    c = a[0].mean(axis=0) / frame.shape[1::-1]
    assert 0.35 < c[0] < 0.65 and 0.5 < c[1] < 0.88
    assert 0.0 <= track.gap_norm[0] < 0.3


def test_mediapipe_lips_no_face_gives_nan():
    with MediapipeLips(video=False) as lips:
        track = lips.track([np.zeros((128, 128, 3), np.uint8)])
    assert not track.detected[0] and np.isnan(track.points).all()
    with pytest.raises(ValueError):
        lips.mesh(np.zeros((8, 8), np.uint8))


def test_dlib_missing_gives_reason(monkeypatch):
    monkeypatch.setattr(lm, "dlib_predictor_path", lambda: None)
    r = dlib_unavailable()
    assert isinstance(r, NotComputed)
    assert r.message == "not computed: install dlib-bin==20.0.1.post1 face_recognition_models==0.3.0"
    with pytest.raises(PdgsError, match="dlib-bin"):
        DlibMouth()


@pytest.mark.parametrize("clip", CLIPS, ids=lambda p: p.stem)
def test_dlib_mouth_on_a_face(clip):
    if dlib_unavailable() is not None:
        pytest.skip(dlib_unavailable().message)
    import dlib

    frames = read_frames(clip, 40, step=2)
    with DlibMouth(video=True) as mouth:
        track = mouth.track(frames)
    assert track.points.shape == (40, 20, 2) and track.detected.all()
    # mouth corners 48 / 54 next to mediapipe's 61 / 291
    with MediapipeLips(video=True) as lips:
        mp_track = lips.track(frames)
    corners = mp_track.points[:, [MP_LIPS.index(61), MP_LIPS.index(291)]]
    assert np.abs(track.points[:, [0, 6]] - corners).max() < 12
    # the mediapipe box stands in for dlib's HOG box: the predicted mouth barely moves
    det = dlib.get_frontal_face_detector()
    hog = []
    for f in frames[:5]:
        box = max(det(f, 1), key=lambda r: r.area())
        shape = mouth._predictor(f, box)
        hog.append([(shape.part(i).x, shape.part(i).y) for i in range(48, 68)])
    assert lmd(track.points[:5], np.array(hog, float)) < 2.0
    # inner-lip openings of the two trackers agree (dlib 62-66 vs mediapipe 13-14)
    dl_gap = np.linalg.norm(track.points[:, 14] - track.points[:, 18], axis=1)
    mp_gap = np.linalg.norm(mp_track.points[:, MP_LIPS.index(13)] - mp_track.points[:, MP_LIPS.index(14)], axis=1)
    assert np.corrcoef(dl_gap, mp_gap)[0, 1] > 0.8
