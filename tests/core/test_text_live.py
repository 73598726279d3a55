"""Live phonemes when the text is known (issue 13, the TTS case): pdgs.phonemes.text_live aligns
each text chunk against its audio as the audio arrives. Its tokens follow the offline forced
alignment of the same text far closer than blind live recognition does, every frame's token
comes within the delay bound, chunks start where the sender says, and long chunks restart in
pauses without losing words."""

from __future__ import annotations

import numpy as np
import pytest

from pdgs.features import load_audio
from pdgs.phonemes import BILABIALS, clean_intervals, phone_to_id, tokens_for_frames
from pdgs.phonemes.g2p import normalize_words
from pdgs.phonemes.sphinx import PhoneAligner, force_align

from media import SPEECH

CHUNK = 640  # 40 ms pushes, as a TTS stream or a microphone delivers them


def _offline(audio: np.ndarray, text: str) -> np.ndarray:
    """The frame tokens of the offline forced alignment (the player's path for a file + transcript)."""
    t = -(-audio.size // CHUNK)
    return tokens_for_frames(clean_intervals(force_align(audio, normalize_words(text))["phones"],
                                             audio.size / 16000), t)


def _stream(phones, audio: np.ndarray, texts=()) -> np.ndarray:
    """Push `audio` in 40 ms chunks, each (sample, text) of `texts` given just before its sample."""
    texts = list(texts)
    got = []
    for pos in range(0, audio.size, CHUNK):
        while texts and texts[0][0] < pos + CHUNK:
            phones.push_text(texts[0][1], texts[0][0])
            texts.pop(0)
        phones.push(audio[pos:pos + CHUNK])
        got.append(phones.tokens())
    phones.flush()
    got.append(phones.tokens())
    return np.concatenate(got)


def _speech(name: str) -> tuple[np.ndarray, str]:
    return load_audio(SPEECH / f"{name}.flac"), (SPEECH / f"{name}.txt").read_text()


def test_phone_aligner_reused_equals_a_fresh_forced_alignment():
    audio, text = _speech("peter")
    words = normalize_words(text)
    aligner = PhoneAligner()
    for _ in range(2):  # the second run on the same decoder gives the same answer
        per_word = aligner.phones(audio, words)
        assert len(per_word) == len(words)
        got = [p for w in per_word for p in w]
        want = [p for p in force_align(audio, words)["phones"] if p[2] != "SIL"]
        got = [p for p in got if p[2] != "SIL"]
        assert [p[2] for p in got] == [p[2] for p in want]
        np.testing.assert_allclose([p[:2] for p in got], [p[:2] for p in want], atol=1e-9)


def test_text_phones_follow_the_forced_alignment_within_the_delay_bound():
    from pdgs.phonemes.live import LivePhones
    from pdgs.phonemes.text_live import TextPhones

    audio, text = _speech("peter")
    offline = _offline(audio, text)
    phones = TextPhones(commit_delay_s=0.2, max_delay_s=0.6)
    live = _stream(phones, audio, [(0, text)])
    assert len(live) == len(offline)
    delays = np.array(phones.delays_s[: len(offline) - 10])  # the last frames come at flush
    assert delays.max() <= 0.6 + 0.04 + 0.02 + 1e-6  # the bound, a chunk, the frame's half
    assert phones.words_final == len(normalize_words(text))
    # measured 0.75 (blind live recognition: 0.38; docs/live.md has five real utterances)
    agree = np.mean(live == offline)
    assert agree > 0.6
    blind = _stream(LivePhones(commit_delay_s=0.2), audio)
    assert agree > np.mean(blind == offline) + 0.15
    bilabial = np.isin(offline, [phone_to_id(p) for p in BILABIALS])
    assert np.mean(live[bilabial] == offline[bilabial]) > 0.3  # "Peter Piper picked a peck ..." (0.53)


@pytest.mark.parametrize("restart_after_s", [5.0, 1.5])
def test_text_chunks_start_where_the_sender_says_and_restarts_keep_every_word(restart_after_s, monkeypatch):
    """peter, 1 s of silence, mother: as two chunks (each text given at its audio's first sample), or
    as one chunk restarted in its pauses; audio before the first chunk is silence."""
    import pdgs.phonemes.text_live as text_live

    monkeypatch.setattr(text_live, "RESTART_AFTER_S", restart_after_s)
    (a, ta), (b, tb) = _speech("peter"), _speech("mother")
    lead, gap = np.zeros(8000, np.float32), np.zeros(16000, np.float32)
    audio = np.concatenate([lead, a, gap, b])
    start_b = lead.size + a.size + gap.size
    offline = np.concatenate([_offline(np.concatenate([lead, a, gap]), ta)[: start_b // CHUNK],
                              _offline(b, tb)])[: -(-audio.size // CHUNK)]
    if restart_after_s == 5.0:
        texts = [(lead.size, ta), (start_b, tb)]
    else:  # one chunk holding both texts, from the start
        texts = [(0, ta + " " + tb)]
    phones = text_live.TextPhones()
    live = _stream(phones, audio, texts)
    assert len(live) == -(-audio.size // CHUNK)
    assert phones.words_final == len(normalize_words(ta)) + len(normalize_words(tb))
    sil = phone_to_id("SIL")
    assert np.all(live[: lead.size // CHUNK - 2] == sil)  # before the first text: silence
    mid = slice((lead.size + a.size) // CHUNK + 8, start_b // CHUNK - 8)
    assert np.all(live[mid] == sil)  # the pause between the sentences
    n = min(len(live), len(offline))
    assert np.mean(live[:n] == offline[:n]) > 0.6
