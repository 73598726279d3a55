"""The player's speech input: any common audio file -> 16 kHz mono samples, the motion model's
features and per-frame phoneme tokens (the same pipeline as dataset preparation)."""

from __future__ import annotations

import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pdgs.errors import PdgsError
from pdgs.timebase import SAMPLE_RATE

SILENCE_RMS = 1e-4       # over the whole file; below it there is nothing to lip-sync to: an idle clip


@dataclass
class Speech:
    """T = ceil(samples / 640) frames of 40 ms."""

    path: Path
    audio: np.ndarray        # [S] float32, 16 kHz mono in [-1, 1]
    features: np.ndarray     # [T, 4, 81] float32 (pdgs.features.compute_features)
    tokens: np.ndarray       # [T] int64 ids of pdgs.phonemes.PHONES
    phoneme_info: dict       # pdgs.phonemes.phonemes_for_audio's info (source, warnings, ...)
    timings_s: dict[str, float] = field(default_factory=dict)  # "features", "phonemes"

    @property
    def num_frames(self) -> int:
        return len(self.features)

    @property
    def duration_s(self) -> float:
        return self.audio.size / SAMPLE_RATE

    @property
    def idle(self) -> bool:
        """Nothing to lip-sync (silent audio, or no voiced phone: only SIL / SP): the player shows
        the rest face, a listening state, instead of running the motion model."""
        from pdgs.phonemes import SIL, SP, phone_to_id

        return not np.any(~np.isin(self.tokens, [phone_to_id(SIL), phone_to_id(SP)]))


def speech_rms(audio: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(audio, dtype=np.float64)))) if audio.size else 0.0


def load_speech_audio(path: str | os.PathLike) -> np.ndarray:
    """[S] float32 16 kHz mono; PdgsError (one line) for missing, unreadable or empty audio. Silent
    audio is speech too (it plays as an idle clip)."""
    from pdgs.features import load_audio

    return load_audio(path, sr=SAMPLE_RATE)


def read_transcript(path: str | os.PathLike) -> str:
    p = Path(path)
    try:
        return p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise PdgsError(f"{p}: transcript not found") from None
    except UnicodeDecodeError:
        raise PdgsError(f"{p}: transcript is not UTF-8 text") from None


def prepare_speech(path: str | os.PathLike, transcript: str | os.PathLike | None = None,
                   textgrid: str | os.PathLike | None = None, asr: str | None = None,
                   asr_model: str | os.PathLike | None = None) -> Speech:
    """Speech file -> features and tokens. transcript: a text file (forced alignment); textgrid: a
    Praat TextGrid with a phone tier; neither: phones from speech recognition (asr: "whisper",
    "pocketsphinx" or None for Whisper when installed; asr_model: a faster-whisper model folder)."""
    from pdgs.features import compute_features
    from pdgs.phonemes import phonemes_for_audio, tokens_for_frames

    if transcript is not None and textgrid is not None:
        raise PdgsError("give --transcript or --textgrid, not both")
    text = read_transcript(transcript) if transcript is not None else None
    if textgrid is not None and not Path(textgrid).is_file():
        raise PdgsError(f"{textgrid}: TextGrid not found")
    choice = None
    if textgrid is None:  # the recogniser and its model file's check before any work
        from pdgs.phonemes.asr import choose_asr
        choice = choose_asr(asr, asr_model)
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    audio = load_speech_audio(path)
    features = compute_features(audio)  # T = ceil(S / 640)
    timings["features"] = time.perf_counter() - t0
    rms = speech_rms(audio)
    if rms < SILENCE_RMS:  # nothing to recognise or align: all silence, the idle clip
        info = {"source": "silence", "words": [], "oov": {}, "warnings": [
            f"{path}: the audio is silent (RMS {rms:.1e} < {SILENCE_RMS:g}): an idle clip with the rest face"]}
        return Speech(Path(path), audio, features, np.zeros(len(features), np.int64), info, timings)
    t0 = time.perf_counter()
    intervals, info = phonemes_for_audio(audio, transcript=text, textgrid=textgrid, asr=choice)
    tokens = tokens_for_frames(intervals, len(features)).astype(np.int64)
    timings["phonemes"] = time.perf_counter() - t0
    return Speech(Path(path), audio, features, tokens, info, timings)
