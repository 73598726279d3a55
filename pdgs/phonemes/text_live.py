"""Phonemes of live speech whose text the sender knows (the TTS case: a voice assistant sends each
sentence's text, then its audio): each text chunk is force-aligned against its audio as the audio
arrives, far more exact than recognising phones blind (pdgs.phonemes.live), with a bounded delay.

How: `push_text(text, at_sample)` says that the audio from `at_sample` on (until the next chunk)
speaks `text`. Within a chunk pocketsphinx aligns the words as the samples come (its alignment
search over the chunk's words, one utterance, read back partially after every push); a word is
final once the search has moved past it and it ended `commit_delay_s` before the newest sample.
Each final word's phones come from a forced alignment of that word with the word before it as
context, on their own audio and `CONTEXT_MARGIN_S` around it (one reused decoder, ~20 ms a word);
the silence between words is SIL. Tokens by the frame-centre rule as offline (FinalPhones).

The delay is bounded: a frame whose centre is `max_delay_s` behind the newest sample gets its
token even inside a word still being spoken (the word's first dictionary phones, as many as its
length so far allows at `MEAN_PHONE_S` each, aligned on the audio up to the horizon; the rest of
the word once it is final). Audio before the first chunk, or
after all of a chunk's words were spoken, is SIL. A chunk's utterance is restarted in a pause after
`RESTART_AFTER_S` of speech so the decoding cost stays flat on long chunks. Words of a chunk the
audio never speaks are dropped at the next chunk.

Shapes: samples [n] float32 at 16 kHz; tokens() -> [k] int16 (pdgs.phonemes.vocab ids)."""

from __future__ import annotations

from collections import deque

import numpy as np

from pdgs.phonemes.final import DITHER, FinalPhones
from pdgs.phonemes.g2p import normalize_words, pronounce
from pdgs.phonemes.intervals import Interval, spread_word_phones
from pdgs.phonemes.live import PAUSE_S
from pdgs.phonemes.sphinx import (
    _FILLERS,
    PAD_S,
    AlignmentError,
    PhoneAligner,
    _decoder,
    add_words,
    decode_chunk,
    stream_segments,
)
from pdgs.timebase import SAMPLE_RATE

COMMIT_DELAY_S = 0.2  # a word ending this long before the newest sample is final (the search revises later)
MAX_DELAY_S = 0.6  # no frame's token waits longer than this behind the newest sample
CONTEXT_MARGIN_S = 0.1  # audio around a final word for its phone alignment
# the phones of a word still running when its first frames reach max_delay_s are aligned on the
# audio so far and ...
PROVISIONAL_STEP_S = 0.16  # ... given this far ahead of the bound at once (one alignment per step)
MEAN_PHONE_S = 0.08  # the provisional layout of a word still running at max_delay_s
RESTART_AFTER_S = 5.0  # a chunk's utterance is restarted at the next pause after this long
RECENT_S = 6.0  # audio kept for the phone alignment of final words and for restarts


class TextPhones(FinalPhones):
    """push_text(text, at_sample) and push(samples), then tokens() -> the tokens [k] int16 of the
    frames that became final; flush() at the end of the input."""

    def __init__(self, commit_delay_s: float = COMMIT_DELAY_S, max_delay_s: float = MAX_DELAY_S,
                 pause_s: float = PAUSE_S, seed: int = 0):
        super().__init__(seed)
        if max_delay_s < commit_delay_s:
            raise ValueError(f"max_delay_s ({max_delay_s}) must be at least commit_delay_s ({commit_delay_s})")
        self.commit_delay_s, self.max_delay_s, self.pause_s = commit_delay_s, max_delay_s, pause_s
        self._dec = _decoder(bestpath=False)  # the streaming word alignment of the current chunk
        self._aligner = PhoneAligner()  # the phones of each final word
        self._chunks: deque[tuple[int, list[str]]] = deque()  # (first sample, words) not yet begun
        self._words: list[str] = []  # the current utterance's words
        self._done = 0  # how many of them are final
        self._utt_start: int | None = None  # sample of the utterance's start (its lead-in), None: none
        self._prev: Interval | None = None  # the last final word (the next one's context)
        self._recent = np.zeros(0, np.float32)  # the newest samples (dithered) ...
        self._recent_base = 0  # ... from this sample on
        self.words_final = 0
        self.provisional_s = 0.0  # seconds of phones given by the max_delay_s rule inside running words

    def push_text(self, text: str, at_sample: int | None = None) -> None:
        """The audio from `at_sample` (default: the next sample pushed) on speaks `text`. A start in
        the past is taken as the next sample; chunks must come in the order of their starts."""
        words = normalize_words(text)
        if not words:
            return
        at = self.samples_in if at_sample is None else max(int(at_sample), self.samples_in)
        if self._chunks and at < self._chunks[-1][0]:
            raise ValueError(f"text chunk at sample {at} comes before the previous one ({self._chunks[-1][0]})")
        self._aligner.add_words(words)
        self._chunks.append((at, words))

    def push(self, samples: np.ndarray) -> None:
        pcm = self._dithered(samples)
        if pcm is None:
            return
        self._keep(pcm)
        i = 0
        while i < pcm.size:
            if self._chunks and self._chunks[0][0] <= self.samples_in:
                self._begin_chunk()
                continue
            n = pcm.size - i
            if self._chunks:
                n = min(n, self._chunks[0][0] - self.samples_in)
            if self._utt_start is not None:
                self._decode(pcm[i:i + n])
            self.samples_in += n
            i += n
        self._update()

    def flush(self) -> None:
        """The end of the input: every word spoken so far is final, silence after it."""
        if self._utt_start is not None:
            self._end_utterance()
        self._commit([], until=self.now_s)
        self._ended = True

    # the current chunk's utterance

    def _begin_chunk(self) -> None:
        _, words = self._chunks.popleft()
        if self._utt_start is not None:
            self._end_utterance()
        self._commit([], until=self.now_s)  # what the last chunk did not speak is silence
        self._prev = None
        self._start_utterance(words, self.samples_in)

    def _start_utterance(self, words: list[str], at: int, replay: np.ndarray | None = None) -> None:
        self._words, self._done = words, 0
        add_words(self._dec, words)
        self._dec.set_align_text(" ".join(words))
        self._dec.start_utt()
        lead = int(PAD_S * SAMPLE_RATE)  # a lead-in of silence, as the offline pass pads
        self._utt_start = at - lead
        self._decode(self._rng.normal(0.0, DITHER, lead).astype(np.float32))
        if replay is not None and replay.size:
            self._decode(replay)

    def _end_utterance(self) -> None:
        self._dec.end_utt()
        for seg in self._words_in(self._segments())[self._done:]:
            self._final_word(seg)
        self._utt_start = None

    def _decode(self, pcm: np.ndarray) -> None:
        decode_chunk(self._dec, pcm)

    def _segments(self) -> list[Interval]:
        return stream_segments(self._dec, self._utt_start)

    def _words_in(self, segs: list[Interval]) -> list[Interval]:
        return [s for s in segs if s[2] not in _FILLERS and not s[2].startswith("[")][: len(self._words)]

    def _update(self) -> None:
        horizon = self.now_s - self.commit_delay_s
        running = None  # the word the search is in, when it is the last thing on its path
        if self._utt_start is not None:
            segs = self._segments()
            words = self._words_in(segs)
            last_is_word = bool(segs) and bool(words) and segs[-1] == words[-1]
            for seg in words[self._done: len(words) - last_is_word]:
                if seg[1] > horizon:
                    break
                self._final_word(seg)
            if self._done == len(words) - last_is_word:
                running = words[-1] if last_is_word else None
                # silence up to the horizon, or up to the running word's start
                self._commit([], until=horizon if running is None else min(horizon, running[0]))
            if self._done == len(self._words):  # the chunk is spoken: what follows is silence
                self._dec.end_utt()
                self._utt_start = None
            elif (running is None and segs and self._done > 0 and segs[-1][0] <= horizon - self.pause_s
                  and (self.samples_in - self._utt_start) / SAMPLE_RATE >= RESTART_AFTER_S):
                self._restart()
        else:
            self._commit([], until=horizon)
        cap = self.now_s - self.max_delay_s  # the bound on the delay
        if self.final_s < cap:
            if running is not None and running[0] < cap:
                until = min(horizon, cap + PROVISIONAL_STEP_S)  # one alignment for several frames
                self.provisional_s += until - max(self.final_s, running[0])
                self._commit(self._running_phones(running, horizon, until), until=until)
            else:
                self._commit([], until=cap)

    def _running_phones(self, word: Interval, horizon: float, cap: float) -> list[Interval]:
        """The phones of a word still running at the horizon, up to `cap`: the word's first k
        dictionary phones (k from how long it has lasted, MEAN_PHONE_S each) aligned, with the word
        before as context, on the audio up to the horizon; the phones before `cap` have the
        horizon's audio after them. Falls back to the k phones laid out evenly from its start."""
        s, _, w = word
        phones = pronounce(w)[0] or ["AH"]
        k = int(np.clip(round((horizon - s) / MEAN_PHONE_S), 1, len(phones)))
        name = w if k == len(phones) else "qzprefix_" + "_".join(p.lower() for p in phones[:k])
        try:
            if name != w:
                add_words(self._aligner.decoder, [name], {name: phones[:k]})
            got = self._aligned(self._prev, (s, horizon, name))
        except AlignmentError:
            got = []
        if not got:
            step = (horizon - s) / k
            got = [(s + i * step, s + (i + 1) * step, p) for i, p in enumerate(phones[:k])]
        return [(a, min(b, cap), p) for a, b, p in got if a < cap]

    def _final_word(self, seg: Interval) -> None:
        """Commit a final word's phones: aligned with the word before as context, its span kept."""
        s, e, _ = seg
        try:
            phones = self._aligned(self._prev, seg, CONTEXT_MARGIN_S)
        except AlignmentError:
            phones = []
        # the word's span is the streaming search's: first phone from s, last to e (without an
        # alignment, its dictionary phones share the span)
        phones = [(max(p0, s), min(p1, e), lab) for p0, p1, lab in phones if p1 > s and p0 < e] or \
            spread_word_phones([seg], pronounce)
        phones[0] = (s, phones[0][1], phones[0][2])
        phones[-1] = (phones[-1][0], e, phones[-1][2])
        self._commit(phones, until=e)
        self._done += 1
        self.words_final += 1
        self._prev = seg

    def _aligned(self, ctx: Interval | None, seg: Interval, margin: float = 0.0) -> list[Interval]:
        """The phones of word `seg` (in seconds of the stream), aligned together with the word
        before it (`ctx`, while its audio is kept) on their audio and `margin` after."""
        s, e, w = seg
        if ctx is not None and ctx[0] < self._recent_base / SAMPLE_RATE:
            ctx = None
        lo = max((ctx[0] if ctx else s) - CONTEXT_MARGIN_S, self._recent_base / SAMPLE_RATE)
        a = int(round(lo * SAMPLE_RATE)) - self._recent_base
        b = int(round((e + margin) * SAMPLE_RATE)) - self._recent_base
        phones = self._aligner.phones(self._recent[max(0, a):max(0, b)], [ctx[2], w] if ctx else [w])[-1]
        return [(lo + p0, lo + p1, lab) for p0, p1, lab in phones if lab != "SIL"]

    def _restart(self) -> None:
        """In a pause: end the utterance and start the next at the final phones' end with the words
        not yet spoken; the samples after that point are decoded again."""
        rest = self._words[self._done:]
        self._dec.end_utt()
        at = int(round(self.final_s * SAMPLE_RATE))
        replay = self._recent[max(0, at - self._recent_base):]
        self._start_utterance(rest, self.samples_in - replay.size, replay)

    def _keep(self, pcm: np.ndarray) -> None:
        self._recent = np.concatenate([self._recent, pcm])
        extra = self._recent.size - int(RECENT_S * SAMPLE_RATE)
        if extra > 0:
            self._recent = self._recent[extra:]
            self._recent_base += extra
