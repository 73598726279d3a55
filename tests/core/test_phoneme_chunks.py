"""Long speech is force-aligned in pieces cut in pauses between the recogniser's words
(pdgs.phonemes.chunks): the cuts never fall inside a word, pieces stay short, and the phones agree
with a single-pass alignment."""

from __future__ import annotations

import numpy as np

from pdgs.phonemes.chunks import cut_points

from media import SHARED, needs_shared


def _words(n: int, rng) -> list[tuple[float, float, str]]:
    out, t = [], 0.3
    for i in range(n):
        d = rng.uniform(0.15, 0.6)
        out.append((t, t + d, f"w{i}"))
        t += d + (rng.uniform(0.3, 1.0) if rng.random() < 0.1 else rng.uniform(0.0, 0.08))
    return out


def test_cuts_fall_in_pauses_and_keep_pieces_short():
    rng = np.random.default_rng(0)
    words = _words(1500, rng)
    duration = words[-1][1] + 0.5
    cuts = cut_points(words, duration, chunk_s=40.0, search_s=10.0)
    edges = [0.0, *cuts, duration]
    assert len(cuts) >= duration / 40.0 - 1
    assert all(0 < b - a <= 40.0 for a, b in zip(edges[:-1], edges[1:], strict=True))
    for c in cuts:  # inside no word
        assert not any(s < c < e for s, e, _ in words), c
    # the widest pause of the last 10 s of each piece was taken
    for a, c in zip(edges[:-2], cuts, strict=True):
        gaps = [(words[j + 1][0] - words[j][1]) for j in range(len(words) - 1)
                if a + 30.0 < 0.5 * (words[j][1] + words[j + 1][0]) <= a + 40.0]
        j = min(range(len(words) - 1), key=lambda j: abs(0.5 * (words[j][1] + words[j + 1][0]) - c))
        assert words[j + 1][0] - words[j][1] == max(gaps)


def test_short_speech_and_one_long_word_are_not_cut():
    assert cut_points([(0.1, 0.5, "a"), (0.6, 1.0, "b")], 1.2) == []
    assert cut_points([(0.0, 90.0, "long")], 91.0) == []  # no pause: one piece


@needs_shared
def test_pieces_agree_with_one_pass_on_real_speech():
    from pdgs.features import load_audio
    from pdgs.phonemes.asr import choose_asr, transcribe
    from pdgs.phonemes.chunks import align_in_chunks
    from pdgs.phonemes.intervals import clean_intervals, tokens_for_frames
    from pdgs.phonemes.pipeline import spoken_word_times
    from pdgs.phonemes.sphinx import force_align

    audio = load_audio(SHARED / "speech" / "news_60s.wav", sr=16000)
    duration = audio.size / 16000
    words = spoken_word_times(transcribe(audio, choose_asr(None, None)).words, duration)
    pieces = align_in_chunks(audio, words, chunk_s=20.0)
    whole = force_align(audio, [w for _, _, w in words])
    assert pieces["chunks"] >= 3 and not pieces["warnings"]
    assert [w for _, _, w in pieces["words"]] == [w for _, _, w in whole["words"]]
    n = int(duration * 25)
    a = tokens_for_frames(clean_intervals(pieces["phones"], duration), n)
    b = tokens_for_frames(clean_intervals(whole["phones"], duration), n)
    assert np.mean(a == b) > 0.9  # measured 0.961
