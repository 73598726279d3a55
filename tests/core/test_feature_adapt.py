"""Speech-mean matching of the features (pdgs.features.adapt) on real speech."""

from __future__ import annotations

import numpy as np
import soundfile

from pdgs.features import compute_features
from pdgs.features.adapt import MIN_SPEECH_FRAMES, match_speech_mean, speech_mean

from media import FACE_WAV


def _features():
    audio, rate = soundfile.read(str(FACE_WAV), dtype="float32")
    assert rate == 16000
    return compute_features(audio if audio.ndim == 1 else audio.mean(1))


def test_a_channel_offset_is_removed_and_the_rest_kept():
    f = _features()
    ref = speech_mean(f)
    offset = np.linspace(-2.0, 1.0, f.shape[1] * f.shape[2], dtype=np.float32).reshape(1, *f.shape[1:])
    moved = f + offset  # another microphone: a log-mel offset per channel (the speech frames are the same)
    back = match_speech_mean(moved, ref)
    np.testing.assert_allclose(speech_mean(back), ref, atol=1e-4)
    # within the clip the frames keep their differences: only a constant per channel moved
    d = back - f
    np.testing.assert_allclose(d, np.broadcast_to(d[:1], d.shape), atol=1e-4)


def test_no_reference_or_too_little_speech_leaves_the_features():
    f = _features()
    assert np.array_equal(match_speech_mean(f, None), f)
    short = f[: MIN_SPEECH_FRAMES // 2]
    assert speech_mean(short) is None
    assert np.array_equal(match_speech_mean(short, speech_mean(f)), short)
