"""Live playback's motion: 16 kHz samples in as they arrive, per-frame deformations out with a
bounded delay. The features (pdgs.features.stream) and the phonemes (pdgs.phonemes.live) are
computed incrementally; frame t's motion is computed once the inputs of frame t + lookahead are
in (the bundle's `motion.lookahead`: 15 frames for a symmetric model, L for `pdgs-train
--lookahead L`), on a window of `history` frames before it, so it equals the offline motion of the
same features and tokens (the model is convolutional in time; both replicate the first frame).

The phones come from the live recogniser, or, when the text being spoken is sent with the audio
(push_text, the TTS case), from aligning that text as the audio comes (pdgs.phonemes.text_live).

Shapes: samples [n] float32; frames come out as LiveFrame(index, deform [V, 3], pose [4, 4]) in
order. Memory: the last history + lookahead frames of inputs."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from pdgs.errors import PdgsError
from pdgs.features.stream import FeatureStream
from pdgs.player.motion import MotionModel, loop_index


@dataclass
class LiveFrame:
    index: int
    deform: np.ndarray  # [V, 3] float32
    pose: np.ndarray  # [4, 4] float64
    token: int = 0  # the frame's own phoneme token (pdgs.phonemes id)
    torso: np.ndarray | None = None  # [3, 4] the torso's motion (bundle.torso_motion); None: at the reference


class TokenSource(Protocol):
    """What LiveMotion needs of a phone source (pdgs.phonemes.live.LivePhones; tests give the
    offline tokens through `GivenTokens`)."""

    def push(self, samples: np.ndarray) -> None: ...

    def flush(self) -> None: ...

    def tokens(self) -> np.ndarray:  # [k] int16: the frames that became final since the last call
        ...


def make_phones(commit_delay_s: float | None = None, text: str | None = None):
    """The live phone source: the text aligner (pdgs.phonemes.text_live, words final 0.2 s behind)
    when the text being spoken is known (`text`: what the audio from its first sample on says), else
    the phone recogniser (pdgs.phonemes.live, phones final 0.1 s behind); `commit_delay_s` for either."""
    from pdgs.phonemes import live, text_live

    if text is None:
        return live.LivePhones(commit_delay_s=live.COMMIT_DELAY_S if commit_delay_s is None else commit_delay_s)
    delay = text_live.COMMIT_DELAY_S if commit_delay_s is None else commit_delay_s
    phones = text_live.TextPhones(commit_delay_s=delay, max_delay_s=max(text_live.MAX_DELAY_S, delay))
    phones.push_text(text, 0)
    return phones


class GivenTokens:
    """Tokens known in advance (a TextGrid, or the offline pipeline), released frame by frame as the
    samples of each frame's centre arrive: for tests and for measuring the motion stage alone."""

    def __init__(self, tokens: np.ndarray):
        self._tokens = np.asarray(tokens, np.int16)
        self.samples_in = 0
        self.frames_out = 0
        self._ended = False

    def push(self, samples: np.ndarray) -> None:
        self.samples_in += int(np.asarray(samples).size)

    def flush(self) -> None:
        self._ended = True

    def tokens(self) -> np.ndarray:
        n = len(self._tokens) if self._ended else min(len(self._tokens), (self.samples_in - 320) // 640 + 1)
        out = self._tokens[self.frames_out:max(self.frames_out, n)]
        self.frames_out += len(out)
        return out


class LiveMotion:
    """push(samples) -> [LiveFrame] of the frames whose inputs are complete; flush() -> the rest."""

    def __init__(self, bundle, model: MotionModel | None = None, phones: TokenSource | None = None,
                 pose_mode: str = "loop", phone_delay_s: float | None = None):
        """phone_delay_s: the user's commit delay (None: each phone source's default), kept for a
        switch to the text aligner (push_text)."""
        if phones is None:
            phones = make_phones(phone_delay_s)
        self.phone_delay_s = phone_delay_s
        self.bundle = bundle
        self.model = model or MotionModel.of(bundle, threads=1)
        self.phones = phones
        self.features = FeatureStream()
        self.lookahead, self.history = bundle.lookahead, bundle.history
        self.phoneme_lookahead = bundle.phoneme_lookahead
        self.pose_mode = pose_mode
        self._feats: list[np.ndarray] = []  # [4, 81] per frame from _base on
        self._tokens: list[int] = []
        self._pushed = self._heard = 0  # samples given to the features, to the phone source
        self._base = 0  # stream index of _feats[0]
        self.frames_out = 0
        self._ended = False

    def _track(self, t: int) -> tuple[np.ndarray, float, np.ndarray | None]:
        """Frame t's head pose [4, 4], blink and torso motion [3, 4] (None in the still mode)."""
        if self.pose_mode == "still":
            return self.bundle.reference_pose.astype(np.float64), 0.0, None
        k = loop_index(t, *self.bundle.train_frames)
        return self.bundle.head_pose[k].astype(np.float64), float(self.bundle.blink[k]), self.bundle.torso_motion[k]

    def hear(self, samples: np.ndarray) -> None:
        """Samples that arrived ahead of their time (a TTS sends faster than real time): the phone
        source gets them now, so its delay is spent before their frames are due; push() then feeds
        the same samples to the features without giving them to the phones twice."""
        x = np.asarray(samples, np.float32).reshape(-1)
        self.phones.push(x)
        self._heard += x.size
        self._tokens += [int(v) for v in self.phones.tokens()]

    def push(self, samples: np.ndarray) -> list[LiveFrame]:
        x = np.asarray(samples, np.float32).reshape(-1)
        self._feats += list(self.features.push(x))
        self._pushed += x.size
        if self._heard < self._pushed:  # the part the phone source has not heard yet
            self.phones.push(x[x.size - (self._pushed - self._heard):])
            self._heard = self._pushed
        self._tokens += [int(v) for v in self.phones.tokens()]
        return self._emit()

    def push_text(self, text: str, at_sample: int) -> None:
        """The audio from stream sample `at_sample` on says `text` (the TTS case). A stream that
        starts with text, before any audio, switches from phone recognition to the text aligner;
        text after recognised audio is refused (PdgsError)."""
        if not hasattr(self.phones, "push_text"):
            if self.phones.samples_in > 0:
                raise PdgsError("text must come before the first audio: this stream's phones are being recognised")
            self.phones = make_phones(self.phone_delay_s, "")
        self.phones.push_text(text, at_sample)

    def flush(self) -> list[LiveFrame]:
        self._feats += list(self.features.flush())
        self.phones.flush()
        self._tokens += [int(v) for v in self.phones.tokens()]
        self._ended = True
        return self._emit()

    def _emit(self) -> list[LiveFrame]:
        known_f, known_t = self._base + len(self._feats), self._base + len(self._tokens)
        if self._ended:
            last = min(known_f, known_t)
        else:  # frames [frames_out, last) have the features and the tokens they depend on
            last = min(known_f - self.lookahead, known_t - self.phoneme_lookahead)
        if last <= self.frames_out:
            return []
        lo = max(self._base, self.frames_out - self.history - 1)
        hi = min(known_f, known_t) if self._ended else min(known_f, last + self.lookahead + 1)
        i0, i1 = lo - self._base, hi - self._base
        feats = np.stack(self._feats[i0:i1])
        toks = np.array(self._tokens[i0:i1], np.int64)
        if toks.size < feats.shape[0]:  # tokens beyond last + phoneme_lookahead: not seen by these frames
            toks = np.concatenate([toks, np.full(feats.shape[0] - toks.size, toks[-1], np.int64)])
        tracks = [self._track(t) for t in range(lo, hi)]  # (pose, blink, torso) of each frame
        blink = np.array([b for _, b, _ in tracks], np.float32)
        deform, _ = self.model.run(feats, toks, blink, block=max(1, hi - lo))
        out = [LiveFrame(t, deform[t - lo], tracks[t - lo][0], int(toks[t - lo]), tracks[t - lo][2])
               for t in range(self.frames_out, last)]
        self.frames_out = last
        # keep only what later frames can still see
        drop = max(0, self.frames_out - self.history - 1 - self._base)  # (tokens may run ahead of features)
        drop = min(drop, len(self._feats), len(self._tokens))
        del self._feats[:drop], self._tokens[:drop]
        self._base += drop
        return out
