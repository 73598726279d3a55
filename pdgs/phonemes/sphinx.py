"""Thin wrappers over pocketsphinx 5 (16 kHz int16 audio): forced alignment with its word-level
fallback, ASR with a confidence, and free phone recognition. Times come back in seconds."""

from __future__ import annotations

import re

import numpy as np

from pdgs.errors import PdgsError
from pdgs.phonemes.g2p import pronounce
from pdgs.timebase import SAMPLE_RATE

FRAME_S = 0.01  # pocketsphinx frames are 10 ms
PAD_S = 0.3  # silence padding: the phone pass fails on digital-silence edges without it
_FILLERS = {"<s>", "</s>", "<sil>", "[NOISE]", "<unk>"}


def _ps():
    try:
        import pocketsphinx
    except ImportError:
        raise PdgsError("pocketsphinx is not installed: it provides alignment and recognition") from None
    return pocketsphinx


def to_pcm(audio_16k: np.ndarray) -> bytes:
    """Float [-1, 1] audio to padded 16-bit PCM with a little dither (exact zeros upset the models)."""
    pad = np.zeros(int(PAD_S * SAMPLE_RATE), np.float32)
    x = np.concatenate([pad, np.asarray(audio_16k, np.float32), pad])
    rng = np.random.default_rng(0)
    x = x + rng.normal(0.0, 3e-5, x.size).astype(np.float32)
    return (np.clip(x, -1.0, 1.0) * 32767.0).astype("<i2").tobytes()


def _word(name: str) -> str:
    return re.sub(r"\(\d+\)$", "", name)


def _run(decoder, pcm: bytes) -> None:
    decoder.start_utt()
    decoder.process_raw(pcm, full_utt=True)
    decoder.end_utt()


def decode_chunk(decoder, pcm: np.ndarray) -> None:
    """Feed float [-1, 1] samples (already dithered) to a decoder inside an utterance."""
    decoder.process_raw((pcm * 32767.0).astype("<i2").tobytes(), no_search=False, full_utt=False)


def stream_segments(decoder, utt_start_sample: int) -> list[tuple[float, float, str]]:
    """The decoder's current best path of the utterance that began at stream sample
    `utt_start_sample`: [(start s, end s, word or phone)] in seconds of the stream."""
    if decoder.hyp() is None:
        return []
    t0 = utt_start_sample / SAMPLE_RATE
    return [(t0 + s.start_frame * FRAME_S, t0 + (s.end_frame + 1) * FRAME_S, _word(s.word)) for s in decoder.seg()]


def _decoder(**kw):
    ps = _ps()
    return ps.Decoder(samprate=SAMPLE_RATE, loglevel="FATAL", **kw)


class AlignmentError(Exception):
    """Forced alignment could not place the transcript on the audio."""


def force_align(audio_16k: np.ndarray, words: list[str]) -> dict:
    """Align `words` to the audio.

    Returns {"words": [(start, end, word)], "phones": [(start, end, phone)] or None when only the
    word pass succeeded, "oov": {word: [phones]}}. Raises AlignmentError
    when even the word pass fails or does not reproduce the words in order."""
    if not words:
        raise AlignmentError("empty transcript")
    pcm = to_pcm(audio_16k)
    d = _decoder(bestpath=False)
    oov = add_words(d, words)
    try:
        d.set_align_text(" ".join(words))
        _run(d, pcm)
    except RuntimeError as exc:
        raise AlignmentError(f"word alignment failed ({exc})") from None
    hyp = d.hyp()
    segs = [(s.start_frame * FRAME_S - PAD_S, (s.end_frame + 1) * FRAME_S - PAD_S, _word(s.word))
            for s in d.seg()] if hyp is not None else []
    word_segs = [s for s in segs if s[2] not in _FILLERS]
    if [w for _, _, w in word_segs] != words:
        raise AlignmentError("the aligner could not place the transcript's words on the speech")
    phones = None
    try:
        d.set_alignment()
        _run(d, pcm)
        al = d.get_alignment()
        if al is not None:
            phones = []
            for w in al:
                for p in w:
                    s = p.start * FRAME_S - PAD_S
                    phones.append((s, s + p.duration * FRAME_S, p.name))
            if not phones or all(p[2] == "SIL" for p in phones):
                phones = None
    except RuntimeError:
        phones = None
    return {"words": word_segs, "phones": phones, "oov": oov}


def recognize_words(audio_16k: np.ndarray) -> tuple[list[tuple[float, float, str]], float]:
    """ASR with the default language model: ([(start, end, word)], confidence in [0, 1]) where the
    confidence is the mean word posterior of the recognised words (0 when nothing was recognised)."""
    pcm = to_pcm(audio_16k)
    d = _decoder()
    _run(d, pcm)
    if d.hyp() is None:
        return [], 0.0
    words, probs = [], []
    for s in d.seg():
        w = _word(s.word)
        if w in _FILLERS or w.startswith("["):
            continue
        words.append((s.start_frame * FRAME_S - PAD_S, (s.end_frame + 1) * FRAME_S - PAD_S, w))
        probs.append(float(s.prob))
    return words, float(np.mean(probs)) if probs else 0.0


def recognize_phones(audio_16k: np.ndarray) -> list[tuple[float, float, str]]:
    """Free phone recognition with the phone language model (labels noisy, boundaries usable)."""
    ps = _ps()
    pcm = to_pcm(audio_16k)
    d = _decoder(lm=None, allphone=f"{ps.get_model_path()}/en-us/en-us-phone.lm.bin",
                 beam=1e-20, pbeam=1e-20, lw=2.0)
    _run(d, pcm)
    if d.hyp() is None:
        return []
    return [(s.start_frame * FRAME_S - PAD_S, (s.end_frame + 1) * FRAME_S - PAD_S, s.word) for s in d.seg()]


def add_words(decoder, words: list[str], given: dict[str, list[str]] | None = None) -> dict[str, list[str]]:
    """Put the words missing from the decoder's dictionary in it (their phones from `given`, else
    pronounce: cmudict, then letter-to-sound rules); -> {word: phones} of those added. Not during an
    utterance."""
    given = given or {}
    new = {w: given.get(w) or pronounce(w)[0] for w in dict.fromkeys(words) if decoder.lookup_word(w) is None}
    for i, (w, phones) in enumerate(new.items()):
        try:  # rebuild the search once, after the last word
            decoder.add_word(w, " ".join(phones), i == len(new) - 1)
        except RuntimeError as exc:
            raise AlignmentError(f"cannot add the word {w!r} ({exc})") from None
    return new


class PhoneAligner:
    """Forced alignment of short pieces on one reused decoder (making a decoder costs ~0.3 s, an
    alignment of a 1 s piece ~20 ms): phones(audio, words) -> per word its [(start, end, phone)]
    in seconds from the piece's start. Words missing from the dictionary are added on first use
    (pronounce: cmudict, then letter-to-sound rules)."""

    def __init__(self):
        self.decoder = _decoder(bestpath=False)

    def add_words(self, words: list[str]) -> None:
        add_words(self.decoder, words)

    def phones(self, audio_16k: np.ndarray, words: list[str]) -> list[list[tuple[float, float, str]]]:
        self.add_words(words)
        pcm = to_pcm(audio_16k)
        try:
            self.decoder.set_align_text(" ".join(words))
            _run(self.decoder, pcm)
            if self.decoder.hyp() is None:
                raise AlignmentError("the words could not be placed on the piece")
            self.decoder.set_alignment()
            _run(self.decoder, pcm)
            al = self.decoder.get_alignment()
        except RuntimeError as exc:
            raise AlignmentError(f"alignment failed ({exc})") from None
        if al is None:
            raise AlignmentError("no alignment")
        out = []
        for w in al:  # read out in one pass (the alignment's iterators are not re-entrant)
            name = w.name
            phones = [(p.start * FRAME_S - PAD_S, (p.start + p.duration) * FRAME_S - PAD_S, p.name) for p in w]
            if name not in _FILLERS and not name.startswith("["):
                out.append(phones)
        if len(out) != len(words):
            raise AlignmentError("the alignment did not reproduce the words")
        return out
