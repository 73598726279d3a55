"""pdgs.pauses: the pause rule shared by the player (offline and live) and the export, on
synthetic audio with known pauses, and the rest blend's known answers."""

from __future__ import annotations

import numpy as np

from pdgs.pauses import (
    LONG_PAUSE_FRAMES,
    QUIET_FRAMES,
    SILENCE_FRAMES,
    eased,
    pause_runs,
    rest_blend,
    rest_frames,
    rest_weights,
)
from pdgs.timebase import SAMPLES_PER_FRAME


def _speech_and_silences(*parts: tuple[str, int]) -> np.ndarray:
    """Audio of ("tone" | "silence", frames) parts."""
    out = []
    for kind, frames in parts:
        n = frames * SAMPLES_PER_FRAME
        out.append(0.1 * np.sin(np.arange(n) * 0.3) if kind == "tone" else np.zeros(n))
    return np.concatenate(out).astype(np.float32)


def test_pauses_are_quiet_runs_of_at_least_quiet_frames():
    audio = _speech_and_silences(("tone", 30), ("silence", QUIET_FRAMES - 1), ("tone", 20),
                                 ("silence", QUIET_FRAMES), ("tone", 20), ("silence", 50))
    second = 30 + QUIET_FRAMES - 1 + 20  # the first quiet run is one frame short of a pause
    assert pause_runs(audio, len(audio) // SAMPLES_PER_FRAME) == [
        (second, second + QUIET_FRAMES), (second + QUIET_FRAMES + 20, second + QUIET_FRAMES + 70)]
    # a recording's noise floor is quiet too: 40 dB under the speech
    noisy = audio + np.float32(0.001) * np.random.default_rng(0).standard_normal(audio.size).astype(np.float32)
    assert len(pause_runs(noisy, len(audio) // SAMPLES_PER_FRAME)) == 2


def test_short_pauses_hold_the_pause_face_a_second_the_silence_face_long_ones_close():
    assert QUIET_FRAMES < SILENCE_FRAMES == 25 < LONG_PAUSE_FRAMES
    # frames: tone 0-29, pause 30-49, tone 50-79, a second's pause 80-104, tone, long pause 135-182, tone
    audio = _speech_and_silences(("tone", 30), ("silence", 20), ("tone", 30), ("silence", SILENCE_FRAMES),
                                 ("tone", 30), ("silence", LONG_PAUSE_FRAMES + 10), ("tone", 30))
    move, hold, silence = rest_weights(audio, len(audio) // SAMPLES_PER_FRAME)
    assert move.dtype == hold.dtype == silence.dtype == np.float32
    assert np.all(move[:28] == 1) and np.all(move[36:44] == 0) and 0 < move[30] < 1 and 0 < move[49] < 1
    assert np.all(hold[:135] == 1)  # the short pauses keep a face of the speaker's ...
    assert np.all(silence[:80] == 0)  # ... the pause face under a second
    second = slice(80 + 6, 105 - 6)  # six frames of ease at each end
    assert np.all(move[second] == 0) and np.all(silence[second] == 1) and 0 < silence[80] < 1
    long_ = slice(135 + 6, 183 - 6)
    assert np.all(move[long_] == 0) and np.all(hold[long_] == 0)
    assert np.all(move[-25:] == 1) and np.all(hold[-25:] == 1) and np.all(silence[-25:] == 0)


def test_rest_frames_are_the_trimmed_silences_of_a_second_or_more():
    intervals = [(0.0, 0.5, "SIL"), (0.5, 1.0, "AA"), (1.0, 2.2, "SIL"), (2.2, 2.5, "AA"), (2.5, 3.6, "sp"),
                 (3.6, 4.55, "SIL")]
    got = rest_frames(intervals, 25, 200)
    assert len(got) == 2  # the 0.5 s and the 0.95 s silences are not rests
    np.testing.assert_array_equal(got[0], np.arange(30, 50))  # centres in [1.2, 2.0) s
    np.testing.assert_array_equal(got[1], np.arange(67, 85))  # [2.7, 3.4) s; "sp" is a pause too
    np.testing.assert_array_equal(rest_frames(intervals, 25, 40)[0], np.arange(30, 40))  # clipped


def test_with_tokens_only_the_silent_frames_of_a_pause_rest():
    from pdgs.phonemes import SIL, SP, phone_to_id

    audio = _speech_and_silences(("tone", 30), ("silence", 25), ("tone", 30))
    n = len(audio) // SAMPLES_PER_FRAME
    tokens = np.full(n, phone_to_id("AA"))
    tokens[30:45], tokens[45:50], tokens[50:55] = phone_to_id(SIL), phone_to_id(SP), phone_to_id("B")
    move, _, _ = rest_weights(audio, n, tokens)
    assert np.all(move[36:44] == 0) and np.all(move[51:55] == 1)  # the /b/ ending the pause moves
    untokened, _, _ = rest_weights(audio, n)
    assert np.all(untokened[36:49] == 0)


def test_eased_reaches_a_zero_run_inside_it_and_leaves_before_its_end():
    w = eased(np.r_[np.ones(10), np.zeros(16), np.ones(10)])  # zeros at 10..25
    assert w[9] == 1 and 0 < w[10] < 1 and np.all(w[15:21] == 0) and 0 < w[25] < 1 and w[26] == 1
    np.testing.assert_array_equal(w[10:26], w[10:26][::-1])  # the same ease out as in


def test_rest_blend_known_answers():
    rng = np.random.default_rng(1)
    d = rng.normal(size=(4, 5, 3)).astype(np.float32)
    face = rng.normal(size=(5, 3)).astype(np.float32)
    mask = np.array([1, 1, 0.5, 0, 0], np.float32)
    move, hold = np.array([1, 0, 0, 0.5], np.float32), np.array([1, 1, 0, 1], np.float32)
    out = rest_blend(d, move, hold, face, mask)
    np.testing.assert_array_equal(out[0], d[0])  # speaking: the model's motion
    np.testing.assert_allclose(out[1, :2], face[:2], rtol=1e-6)  # a pause: the pause face where masked
    np.testing.assert_allclose(out[1, 2], (d[1, 2] + face[2]) / 2, rtol=1e-5)
    np.testing.assert_array_equal(out[1:, 3:], d[1:, 3:])  # eyes and brows go on
    assert np.all(out[2, :2] == 0)  # a long pause: the closed neutral
    np.testing.assert_allclose(out[3, 0], (d[3, 0] + face[0]) / 2, rtol=1e-5)
    for t in range(4):  # one frame with scalar weights (the live loop) = the batch
        np.testing.assert_array_equal(rest_blend(d[t], move[t], hold[t], face, mask), out[t])
    # the silence face takes the pause face's place by the silence weight; no silence face: as before
    quiet = rng.normal(size=(5, 3)).astype(np.float32)
    silence = np.array([1, 1, 1, 0.5], np.float32)
    out = rest_blend(d, move, hold, face, mask, silence, quiet)
    np.testing.assert_array_equal(out[0], d[0])  # speaking: the model's motion, whatever the weight
    np.testing.assert_allclose(out[1, :2], quiet[:2], rtol=1e-6)
    assert np.all(out[2, :2] == 0)  # a long pause: the closed neutral still
    np.testing.assert_allclose(out[3, 0], (d[3, 0] + (face[0] + quiet[0]) / 2) / 2, atol=1e-6)
    np.testing.assert_array_equal(rest_blend(d, move, hold, face, mask, silence, None),
                                  rest_blend(d, move, hold, face, mask))
    for t in range(4):
        np.testing.assert_array_equal(rest_blend(d[t], move[t], hold[t], face, mask, silence[t], quiet), out[t])


def test_pauses_of_a_noisy_recording_are_found_at_its_floor():
    """A phone in a room: the pauses sit 20 dB under the speech, above the 28 dB rule; they are
    pauses at the floor's level, and speech 10 dB softer than the rest never is."""
    rng = np.random.default_rng(2)
    n = 60 * SAMPLES_PER_FRAME
    loud = 0.1 * np.sin(np.arange(n) * 0.3)
    soft = 0.03 * np.sin(np.arange(n) * 0.3)  # ~10 dB under the loud speech
    floor = 0.1 * 10 ** (-20 / 20) / np.sqrt(2) * rng.standard_normal(n)  # 20 dB under
    audio = np.concatenate([loud, floor[:25 * SAMPLES_PER_FRAME], loud, soft, loud, floor]).astype(np.float32)
    got = pause_runs(audio, len(audio) // SAMPLES_PER_FRAME)
    assert got == [(60, 85), (265, 325)], got
