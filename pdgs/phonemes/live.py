"""Phonemes as the speech arrives, with a bounded delay: pocketsphinx's phone recogniser decodes
each chunk of 16 kHz samples as it comes (the same decoder as `sphinx.recognize_phones`), and a
phone is final, never revised, up to `commit_delay_s` before the newest sample. Frame t
gets its token by the frame-centre rule once the final phones reach its centre (t + 0.5) / 25 s.

The utterance is restarted in a pause (a final SIL of at least `pause_s`) or after `max_utterance_s`,
so decoding cost and memory stay flat on endless input. The delay of each frame's token (newest
sample time minus the frame's centre, when the token is given) is recorded in `delays_s`: about
commit_delay_s plus the chunk, whatever the phone's length, since a phone still running at the
horizon is final up to it."""

from __future__ import annotations

import numpy as np

from pdgs.phonemes.final import DITHER, FinalPhones
from pdgs.phonemes.intervals import Interval
from pdgs.phonemes.sphinx import PAD_S, _decoder, _ps, decode_chunk, stream_segments
from pdgs.phonemes.vocab import SIL, SP
from pdgs.timebase import SAMPLE_RATE

# a phone ending this long before the newest sample is final: 0.1 s agrees with offline recognition
# as well as 0.2 s did (0.48 / 0.48 on the fixture, 0.64 / 0.66 on LJ001-0001; docs/live.md) and
# lets a --live bundle stay under 250 ms behind the speech
COMMIT_DELAY_S = 0.1
PAUSE_S = 0.3  # a final silence this long ends the utterance
MAX_UTTERANCE_S = 10.0  # ... as does this much speech without one (at the next phone boundary)


class LivePhones(FinalPhones):
    """push(samples) then tokens() -> the tokens [k] int16 of the frames that became final."""

    def __init__(self, commit_delay_s: float = COMMIT_DELAY_S, pause_s: float = PAUSE_S,
                 max_utterance_s: float = MAX_UTTERANCE_S, seed: int = 0):
        super().__init__(seed)
        ps = _ps()
        self._dec = _decoder(lm=None, allphone=f"{ps.get_model_path()}/en-us/en-us-phone.lm.bin",
                             beam=1e-20, pbeam=1e-20, lw=2.0)
        self.commit_delay_s, self.pause_s, self.max_utterance_s = commit_delay_s, pause_s, max_utterance_s
        self._utt_start = 0  # sample where the current utterance began
        self._in_utt = False
        self._recent = np.zeros(0, np.float32)  # the newest samples (dithered), to decode again after a restart

    @property
    def max_delay_s(self) -> float:
        """The longest a frame's token waits behind the newest sample (a chunk comes on top)."""
        return self.commit_delay_s

    def push(self, samples: np.ndarray) -> None:
        pcm = self._dithered(samples)
        if pcm is None:
            return
        keep = int(2 * (self.commit_delay_s + 0.5) * SAMPLE_RATE)
        self._recent = np.concatenate([self._recent, pcm])[-keep:]
        if not self._in_utt:  # the stream's start: a lead-in of silence, as the offline pass pads
            self._dec.start_utt()
            self._in_utt = True
            lead = int(PAD_S * SAMPLE_RATE)
            self._utt_start = -lead
            self._decode(self._rng.normal(0.0, DITHER, lead).astype(np.float32))
        self._decode(pcm)
        self.samples_in += pcm.size
        segs = self._segments()
        horizon = self.now_s - self.commit_delay_s
        # final: everything before the horizon, a phone still running there up to it (bounded delay)
        self._commit([(a, min(b, horizon), lab) for a, b, lab in segs if a < horizon])
        utt_s = (self.samples_in - self._utt_start) / SAMPLE_RATE
        last = self.final[-1] if self.final else None
        in_pause = last is not None and last[2] in (SIL, SP) and last[1] - last[0] >= self.pause_s
        restart = (in_pause and utt_s >= 1.0) or utt_s >= self.max_utterance_s
        if restart and self.final_s > self._utt_start / SAMPLE_RATE:
            self._restart()

    def flush(self) -> None:
        """The end of the input: every phone is final, up to the newest sample."""
        if self._in_utt:
            self._dec.end_utt()
            self._in_utt = False
            self._commit(self._segments(), until=self.now_s)
        self._ended = True

    def _decode(self, pcm: np.ndarray) -> None:
        decode_chunk(self._dec, pcm)

    def _segments(self) -> list[Interval]:
        return stream_segments(self._dec, self._utt_start)

    def _restart(self) -> None:
        """End the utterance at the final phones' end and start the next one there: the samples
        after it (at most commit_delay_s and a chunk) are decoded again in the new utterance."""
        self._dec.end_utt()
        self._commit([s for s in self._segments() if s[1] <= self.final_s + 1e-6])
        tail = min(self._recent.size, max(0, self.samples_in - int(round(self.final_s * SAMPLE_RATE))))
        self._utt_start = self.samples_in - tail
        self._dec.start_utt()
        if tail > 0:
            self._decode(self._recent[self._recent.size - tail:])
