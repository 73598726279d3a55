"""The final phone track of a live phone source: phones appended in time order, never revised, and
the frame tokens they decide (the offline frame-centre rule: frame t gets the phone that holds
its centre (t + 0.5) / 25 s, once the final phones reach that centre). Shared by the live phone
recogniser (pdgs.phonemes.live) and the live text aligner (pdgs.phonemes.text_live).

`delays_s` records, per frame, how far behind the newest sample its token was given (the newest
sample time minus the frame's centre): the phone track's delay."""

from __future__ import annotations

from array import array

import numpy as np

from pdgs.phonemes.intervals import Interval, clean_intervals
from pdgs.phonemes.vocab import SIL, SP, phone_to_id
from pdgs.timebase import FPS, SAMPLE_RATE, SAMPLES_PER_FRAME

DITHER = 3e-5  # exact digital zeros upset the acoustic model (as sphinx.to_pcm)


class FinalPhones:
    """Subclasses count `samples_in` and set `_ended` at the end of the input."""

    def __init__(self, seed: int = 0):
        self._rng = np.random.default_rng(seed)
        self.samples_in = 0
        self._ended = False
        self.final: list[Interval] = []  # final phones, tiling [0, final_s) (only the recent ones kept)
        self.final_s = 0.0
        self.frames_out = 0
        self.delays_s = array("f")  # per frame (4 bytes each)

    def _dithered(self, samples: np.ndarray) -> np.ndarray | None:
        """The pushed samples [n] as the decoder takes them (a little dither: exact digital zeros
        upset the acoustic model); None for an empty push; RuntimeError after flush()."""
        x = np.asarray(samples, np.float32).reshape(-1)
        if x.size == 0:
            return None
        if self._ended:
            raise RuntimeError(f"{type(self).__name__}: push after flush")
        return np.clip(x + self._rng.normal(0.0, DITHER, x.size).astype(np.float32), -1.0, 1.0)

    @property
    def now_s(self) -> float:
        return self.samples_in / SAMPLE_RATE

    def tokens(self) -> np.ndarray:
        """Tokens [k] int16 of the frames whose centre the final phones now cover, in order from the
        last call on (at the end of the input: every frame the samples reach)."""
        out = []
        while (self.frames_out + 0.5) / FPS < self.final_s - 1e-9 or (
                self._ended and self.frames_out < -(-self.samples_in // SAMPLES_PER_FRAME)):
            centre = (self.frames_out + 0.5) / FPS
            out.append(self._label_at(centre))
            self.delays_s.append(self.now_s - centre)
            self.frames_out += 1
        return np.array([phone_to_id(lab) for lab in out], np.int16)

    def _label_at(self, t: float) -> str:
        for s, e, lab in reversed(self.final):
            if s <= t < e:
                return lab
            if e <= t:
                break
        return SIL

    def _commit(self, segs: list[Interval], until: float | None = None) -> None:
        """Append the phones after final_s (earlier parts of `segs` are already final and stay) and
        move final_s to their end, or to `until` when that is later (silence up to it)."""
        new = [(max(s, self.final_s), e, lab) for s, e, lab in segs if e > self.final_s + 1e-6]
        end = max([e for _, e, _ in new] + [self.final_s if until is None else until])
        if end <= self.final_s + 1e-6:
            return
        cleaned = clean_intervals([(s - self.final_s, e - self.final_s, lab) for s, e, lab in new], end - self.final_s)
        # merge a silence with the final one before it (clean_intervals works per piece)
        for s, e, lab in cleaned:
            s, e = s + self.final_s, e + self.final_s
            if self.final and lab in (SIL, SP) and self.final[-1][2] in (SIL, SP):
                self.final[-1] = (self.final[-1][0], e, SIL)
            else:
                self.final.append((s, e, lab))
        self.final_s = end
        if len(self.final) > 64:  # only the recent phones are looked up
            del self.final[:-32]
