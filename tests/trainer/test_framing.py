"""The crop choice (trainer/prepare/framing.py) on synthetic face tracks with known answers, the
moving-person and moving-camera warnings, `--crop` parsing; and on the shared portrait clip
(HEVC, 1080x1920, small face) the framed face at --size 256."""

import numpy as np
import pytest

from pdgs.errors import PdgsError
from pdgs.trainer.prepare import framing
from pdgs.trainer.prepare.config import PrepareConfig
from pdgs.trainer.prepare.framing import FaceSamples

from media import SHARED, needs_shared


def track(centres, height, frames=None) -> FaceSamples:
    """A face of the given forehead-to-chin height at each centre (pixels); mesh bounds a face
    0.8 x height wide and height tall (the forehead point is the top, the chin the bottom)."""
    c = np.asarray(centres, np.float64).reshape(-1, 2)
    h = np.full(len(c), float(height))
    ext = np.stack([c[:, 0] - 0.4 * h, c[:, 1] - h / 2, c[:, 0] + 0.4 * h, c[:, 1] + h / 2], 1)
    frames = np.arange(len(c)) * 12 if frames is None else np.asarray(frames)
    return FaceSamples(frames, c, h, ext, 0.3 * h, len(c))


def test_centred_face_gets_the_documented_share_and_place():
    crop = framing.choose_crop("auto", 1920, 1080, track([(960, 540)] * 5, 200))
    assert crop.mode == "auto" and crop.pad == (0, 0, 0, 0)
    assert abs(crop.side - 200 / framing.FACE_SHARE) <= 2 and crop.side % 2 == 0
    assert abs(crop.face_share - framing.FACE_SHARE) < 0.01
    assert abs(crop.x0 + crop.side / 2 - 960) <= 2
    assert abs(crop.y0 + framing.FACE_Y * crop.side - 540) <= 2
    assert framing.crop_warnings(crop, track([(960, 540)] * 5, 200), 256) == []


def test_face_near_the_top_is_clamped_then_padded():
    # near the edge, room to spare: the crop moves inside the frame, no padding
    crop = framing.choose_crop("auto", 1080, 1920, track([(540, 200)] * 3, 200))
    assert crop.y0 == 0 and crop.pad == (0, 0, 0, 0)
    assert 200 - 100 >= crop.y0 + framing.EDGE_MARGIN * crop.side  # the forehead keeps its margin
    # the forehead 10 px under the frame's top: moving inside would cut it, so the crop reaches
    # above the frame by the least that keeps the margin, and the decoder repeats the top row
    crop = framing.choose_crop("auto", 1080, 1920, track([(540, 110)] * 3, 200))
    ideal = 110 - framing.FACE_Y * crop.side
    assert ideal < crop.y0 < 0 and crop.pad[1] == -crop.y0 and crop.pad[0] == crop.pad[2] == crop.pad[3] == 0
    assert abs(10 - (crop.y0 + framing.EDGE_MARGIN * crop.side)) <= 2
    w = framing.crop_warnings(crop, track([(540, 110)] * 3, 200), 256)
    assert any("near the frame's edge" in x for x in w)
    # and at a side edge
    crop = framing.choose_crop("auto", 1920, 1080, track([(30, 540)] * 3, 200))
    assert crop.x0 < 0 and crop.pad[0] == -crop.x0 and crop.pad[2] == 0


def test_tiny_face_in_a_big_frame_keeps_the_share_and_warns_about_upscaling():
    faces = track([(3000, 900)] * 4, 60)
    crop = framing.choose_crop("auto", 3840, 2160, faces)
    assert abs(crop.face_share - framing.FACE_SHARE) < 0.02 and crop.side < 256
    w = framing.crop_warnings(crop, faces, 256)
    assert any("upscaled" in x for x in w)
    assert not any("upscaled" in x for x in framing.crop_warnings(crop, faces, crop.side))


def test_framed_source_keeps_its_square_and_full_and_user_boxes():
    # a benchmark-style clip: the face already fills more than FRAMED_SHARE of the square
    faces = track([(256, 290)] * 4, 300)
    crop = framing.choose_crop("auto", 512, 512, faces)
    assert crop.box == (0, 0, 512) and crop.mode == "auto" and abs(crop.face_share - 300 / 512) < 1e-6
    # full: the largest square, centred on the face as far as the frame allows
    full = framing.choose_crop("full", 1920, 1080, track([(300, 500)] * 3, 100))
    assert full.box == (0, 0, 1080) and full.mode == "full"
    full = framing.choose_crop("full", 1920, 1080, track([(1000, 500)] * 3, 100))
    assert full.box == (460, 0, 1080)
    assert framing.choose_crop("full", 640, 480, None).box == (80, 0, 480)
    user = framing.choose_crop((10, 20, 300), 640, 480, None)
    assert user.box == (10, 20, 300) and user.mode == "user"
    with pytest.raises(PdgsError, match="outside the 640x480 frame"):
        framing.choose_crop((400, 20, 300), 640, 480, None)


def test_no_face_falls_back_to_the_centred_square_with_a_warning():
    none = framing.faces_from_landmarks([], np.zeros((0, 478, 2)), n_sampled=9)
    crop = framing.choose_crop("auto", 1080, 1920, none)
    assert crop.box == (0, 420, 1080) and crop.face_share is None
    assert any("no face found in 9 sampled frames" in x for x in framing.crop_warnings(crop, none, 256))


def test_a_face_that_moves_is_named_by_frame():
    centres = [(960, 540)] * 8 + [(960 + 80, 540)] * 2 + [(960, 540)] * 2
    faces = track(centres, 200)
    crop = framing.choose_crop("auto", 1920, 1080, faces)
    w = [x for x in framing.crop_warnings(crop, faces, 256) if x.startswith("moving person")]
    assert len(w) == 1 and "frames 96, 108 " in w[0]  # samples 8 and 9, 12 frames apart
    steady = track([(960 + 5 * np.sin(i), 540) for i in range(12)], 200)
    assert not framing.crop_warnings(framing.choose_crop("auto", 1920, 1080, steady), steady, 256)


def test_background_motion_named_outside_the_person():
    import cv2
    rng = np.random.default_rng(1)
    scene = cv2.GaussianBlur(rng.integers(0, 255, (160, 200, 3), np.uint8), (0, 0), 1.5)
    scene = cv2.normalize(scene, None, 0, 255, cv2.NORM_MINMAX)  # a textured wall, full contrast
    person = np.zeros((128, 128), np.uint8)
    cv2.circle(person, (64, 80), 40, 255, -1)
    still = [scene[10:138, 30:158].copy() for _ in range(6)]
    ids = [0, 10, 20, 30, 40, 50]
    for f in still:  # the person changes, the background does not
        f[person > 0] = rng.integers(0, 255, 3)
    plate = scene[10:138, 30:158]
    got = framing.background_motion(still, [person] * 6, ids, plate)
    assert got["changed_frames"] == [] and got["max_changed_share"] < 0.01
    # the camera pans 3 px per sample from the fourth on
    pan = [scene[10:138, 30 + 3 * max(0, i - 2): 158 + 3 * max(0, i - 2)].copy() for i in range(6)]
    got = framing.background_motion(pan, [person] * 6, ids, plate)
    assert got["changed_frames"] == [30, 40, 50]
    w = framing.background_motion_warnings(got)
    assert len(w) == 1 and "frames 30, 40, 50" in w[0]


def test_crop_setting_is_parsed_and_checked():
    assert framing.parse_crop(" Auto ") == "auto" and framing.parse_crop("full") == "full"
    assert framing.parse_crop("10, 20, 300") == (10, 20, 300)
    assert PrepareConfig(crop=" 10, 20,300").crop == "10,20,300"
    assert PrepareConfig().crop == "auto"
    for bad in ("centre", "1,2", "1,2,3,4", "-5,0,100", "0,0,8", "a,b,c"):
        with pytest.raises(PdgsError, match="--crop"):
            PrepareConfig(crop=bad)


def test_bad_crop_is_one_line_error(capsys, tmp_path):
    from pdgs.trainer.prepare.cli import main
    assert main(["video.mp4", "--out", str(tmp_path / "o"), "--crop", "1,2"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--crop must be auto, full or X,Y,SIZE" in err[0]


@needs_shared
def test_portrait_clip_face_fills_the_share_at_256():
    """The shared phone-style clip (1080x1920 HEVC, the face about 1/8 of the height): after the
    auto crop, at --size 256, the face (forehead to chin) is FACE_SHARE of every frame's height
    within 0.1 (the person leans in and out) and the lips are at least 40 px wide (median over
    frames; 12 px with the old crop)."""
    from pdgs.trainer.prepare import media
    from pdgs.trainer.prepare.track import FaceTracker
    video = SHARED / "video" / "portrait_hevc_20s.mp4"
    info = media.probe(video)
    crop, faces, _ = framing.decide(video, info, "auto", 256)
    assert crop.mode == "auto" and 256 <= crop.side < 1080 and crop.pad == (0, 0, 0, 0)
    tracker = FaceTracker()
    share, lips = [], []
    try:
        for rgb in media.stream_frames(video, 256, crop.box, frame=(info.width, info.height)):
            lm = tracker.track(np.ascontiguousarray(rgb))
            if lm is not None:
                share.append(np.linalg.norm(lm[framing.FOREHEAD, :2] - lm[framing.CHIN, :2]) / 256)
                lips.append(np.linalg.norm(lm[61, :2] - lm[291, :2]))
    finally:
        tracker.close()
    n = round(info.duration * 25)
    assert len(share) >= 0.98 * n
    share, lips = np.asarray(share), np.asarray(lips)
    assert abs(np.median(share) - framing.FACE_SHARE) < 0.04
    assert np.all(np.abs(share - framing.FACE_SHARE) < 0.1), (share.min(), share.max())
    assert np.median(lips) >= 40 and np.percentile(lips, 5) >= 34, (np.median(lips), lips.min())
