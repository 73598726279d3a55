"""What a user meets in pdgs-play, on the shipped avatar (no ../shared needed): silent speech and
speech without a voiced phone play an idle clip with the rest face and one warning; a progress
bar on stderr while writing, hidden by --quiet; outputs with the user's ordinary permissions."""

from __future__ import annotations

import os
import stat

import cv2
import numpy as np
import pytest

from pdgs.atomic import current_umask
from pdgs.features import write_wav16
from pdgs.phonemes import Tier, write_textgrid
from pdgs.player.cli import main
from pdgs.player.gpu.context import adapter_available
from pdgs.timebase import SAMPLE_RATE, SAMPLES_PER_FRAME

from media import REPO

pytestmark = pytest.mark.skipif(not adapter_available(), reason="no wgpu adapter (install mesa-vulkan-drivers)")

BUNDLE = REPO / "exported_models" / "obama"
SAMPLES = 8000  # 0.5 s: 13 frames


def _rest_frame() -> np.ndarray:
    """The avatar with no deformation at its reference pose, as 8-bit RGB."""
    from pdgs.pixels import to_rgb8
    from pdgs.player.bundle import load_bundle
    from pdgs.player.play import BundlePlayer

    bundle = load_bundle(BUNDLE)
    return to_rgb8(BundlePlayer(bundle).frame(np.zeros((bundle.num_vertices, 3), np.float32),
                                              bundle.reference_pose))


def _mouth_box(rest: np.ndarray) -> tuple[slice, slice]:
    """Rows and columns of the mouth (mediapipe's outer lip points, a quarter mouth width around)."""
    from pdgs.eval.metrics.landmarks import MediapipeLips

    with MediapipeLips(video=False) as mp:
        m = mp.mesh(rest)
    lips = m[[61, 291, 0, 17]]
    pad = 0.25 * (lips[1, 0] - lips[0, 0])
    (x0, y0), (x1, y1) = lips.min(0) - pad, lips.max(0) + pad
    return slice(int(y0), int(y1) + 1), slice(int(x0), int(x1) + 1)


def _assert_listening(frames) -> None:
    """The mouth at the closed-lip neutral in every frame (the upper face is the motion model's:
    brows and blinks go on; Gaussians bound across the rest mask's band above the lip move a little:
    the obama of 2026-12-20 changes at most 6 of the box's 2911 pixels, all on its top edge beside the
    nose, by up to 10 levels; a mouth that opens changes hundreds)."""
    rest = _rest_frame()
    rows, cols = _mouth_box(rest)
    for f in frames:
        diff = np.abs(f[rows, cols].astype(int) - rest[rows, cols])
        moved = float(np.mean(diff.max(-1) > 3))
        assert moved <= 0.005 and diff.mean() <= 0.2, (moved, diff.max(), diff.mean())


def _frames(folder) -> list[np.ndarray]:
    return [cv2.imread(str(p))[..., ::-1] for p in sorted(folder.glob("frame_*.png"))]


def test_silent_speech_plays_the_rest_face_with_one_warning(tmp_path, capfd):
    audio = tmp_path / "silence.wav"
    write_wav16(audio, np.zeros(SAMPLES, np.float32))
    out = tmp_path / "frames"
    assert main([str(BUNDLE), "--audio", str(audio), "--frames", str(out), "--pose", "still", "--quiet"]) == 0
    err = [ln for ln in capfd.readouterr().err.splitlines() if "pdgs-play" in ln]
    assert len(err) == 1 and err[0].startswith("pdgs-play: warning: ") and "silent" in err[0] \
        and "idle clip with the rest face" in err[0], err
    frames = _frames(out)
    assert len(frames) == -(-SAMPLES // SAMPLES_PER_FRAME)
    _assert_listening(frames)


def test_speech_without_a_voiced_phone_is_idle_too(tmp_path, capfd):
    rng = np.random.default_rng(0)
    audio = tmp_path / "breath.wav"
    write_wav16(audio, rng.normal(0, 0.05, SAMPLES).astype(np.float32))  # loud enough, nothing said
    grid = tmp_path / "breath.TextGrid"
    write_textgrid(grid, [Tier("phones", ((0.0, SAMPLES / SAMPLE_RATE, "sil"),))], 0.0, SAMPLES / SAMPLE_RATE)
    out = tmp_path / "frames"
    assert main([str(BUNDLE), "--audio", str(audio), "--textgrid", str(grid), "--frames", str(out),
                 "--pose", "still", "--quiet"]) == 0
    err = capfd.readouterr().err
    assert "no voiced phone" in err and "pdgs-play: error" not in err
    _assert_listening(_frames(out))


def test_progress_bar_and_quiet_and_permissions(tmp_path, capfd):
    audio = tmp_path / "silence.wav"
    write_wav16(audio, np.zeros(SAMPLES, np.float32))
    frames = -(-SAMPLES // SAMPLES_PER_FRAME)
    out = tmp_path / "idle.mp4"
    assert main([str(BUNDLE), "--audio", str(audio), "--out", str(out)]) == 0
    err = capfd.readouterr().err
    assert "pdgs-play: 100%" in err and f"{frames}/{frames}" in err and "frame/s" in err  # count, rate
    assert stat.S_IMODE(os.stat(out).st_mode) == 0o666 & ~current_umask()  # not mkstemp's 0600
    assert main([str(BUNDLE), "--audio", str(audio), "--out", str(out), "--quiet"]) == 0
    assert "pdgs-play: 100%" not in capfd.readouterr().err
    assert main([str(BUNDLE), "--audio", str(audio), "--frames", str(tmp_path / "f")]) == 0
    assert f"{frames}/{frames}" in capfd.readouterr().err
    assert all(stat.S_IMODE(os.stat(p).st_mode) == 0o666 & ~current_umask() for p in (tmp_path / "f").iterdir())


def test_the_listening_face_blinks(tmp_path):
    """Silence with --pose loop: the eyes follow the training video's blink track (the motion model
    and the blink shape move the eyes; only the lower face rests): at the track's strongest blink the
    rendered eyelids (mediapipe on the frames the user sees) are far closer than where the track's
    eyes are open."""
    from pdgs.eval.metrics.landmarks import MediapipeLips
    from pdgs.player.bundle import load_bundle

    bundle = load_bundle(BUNDLE)
    first = bundle.train_frames[0]
    n = 75
    blinks = bundle.blink[first:first + n]
    shut, open_ = int(np.argmax(blinks)), int(np.argmin(blinks))
    assert blinks[shut] > 0.5 > blinks[open_]
    audio = tmp_path / "silence.wav"
    write_wav16(audio, np.zeros(n * SAMPLES_PER_FRAME, np.float32))
    out = tmp_path / "frames"
    assert main([str(BUNDLE), "--audio", str(audio), "--frames", str(out), "--pose", "loop", "--quiet"]) == 0
    frames = _frames(out)

    def lid_gap(k):
        """Mean over both eyes of the upper-lower lid distance over the eye's width."""
        with MediapipeLips(video=False) as mp:
            m = mp.mesh(frames[k])
        return np.mean([np.linalg.norm(m[up] - m[lo]) / np.linalg.norm(m[a] - m[b])
                        for up, lo, a, b in ((159, 145, 33, 133), (386, 374, 362, 263))])

    # shipped obama: 0.23 against 0.35 (mediapipe reads a rendered blink as a half-closed eye; a
    # motion model alone closes the lids by 0.2 of the 7 mm a real blink does)
    assert lid_gap(shut) < 0.8 * lid_gap(open_)
