"""One entry point from speech to phone intervals, shared by dataset preparation and the player:
a user's TextGrid, else forced alignment of a transcript, else ASR (Whisper by default, or
pocketsphinx) then pocketsphinx alignment of its words, else Whisper's own word times, else phone
recognition; every fallback is recorded in `info["warnings"]`, the recogniser in `info["asr"]`."""

from __future__ import annotations

import os

import numpy as np

from pdgs.errors import PdgsError
from pdgs.phonemes.asr import AsrChoice, choose_asr, transcribe
from pdgs.phonemes.chunks import CHUNK_SECONDS, align_in_chunks
from pdgs.phonemes.g2p import normalize_words, pronounce
from pdgs.phonemes.intervals import clean_intervals, spread_word_phones
from pdgs.phonemes.sphinx import AlignmentError, force_align, recognize_phones
from pdgs.phonemes.textgrid import phone_tier, read_textgrid
from pdgs.timebase import SAMPLE_RATE

# mean word posterior (pocketsphinx) or word probability (Whisper) below which ASR text is not trusted
ASR_MIN_CONFIDENCE = {"pocketsphinx": 0.35, "whisper": 0.4}
# Whisper tiny.en's mean word probability below which the speech is reported as probably not English
# (measured: 0.84-0.95 on the shared English recordings; 0.22-0.55 on Spanish and German espeak-ng
# speech and on time-reversed English, where it hallucinates fluent English; but also 0.41 on an
# espeak-ng English tongue twister). A hint, not a language identifier: such speech still gets
# phones from the English models, approximate ones.
ENGLISH_MIN_CONFIDENCE = 0.7
MISMATCH_SPEECH_IN_SILENCE = 0.3  # alignment rejected when this share of loud frames lies in silence


def _loud_frames(audio: np.ndarray) -> np.ndarray:
    """[N10ms] bool: frames within 30 dB of the loud end of the recording (i.e. speech)."""
    n = audio.size // 160
    if n == 0:
        return np.zeros(0, bool)
    e = 10 * np.log10(np.mean(audio[: n * 160].reshape(n, 160) ** 2, axis=1) + 1e-10)
    return e > max(np.percentile(e, 95) - 30.0, -70.0)


def _speech_in_silence(audio: np.ndarray, words: list) -> float:
    """Share of loud 10 ms frames that fall outside every aligned word."""
    loud = _loud_frames(audio)
    if not loud.any():
        return 0.0
    covered = np.zeros(loud.size, bool)
    for s, e, _ in words:
        covered[max(0, int(s * 100)):max(0, int(np.ceil(e * 100)))] = True
    return float(np.mean(~covered[loud]))


def _align_text(audio, words, duration, info, label, timed=None):
    """Forced alignment with the word-level fallback; raises AlignmentError on failure or mismatch.
    timed: the recogniser's [(start, end, word)]: long speech is then aligned in pieces (chunks.py)."""
    if timed is not None and duration > CHUNK_SECONDS:
        r = align_in_chunks(audio, timed)
        info["alignment_chunks"] = r["chunks"]
        if r["warnings"]:
            info["alignment_fallbacks"] = r["warnings"]
            info["warnings"].append(f"{len(r['warnings'])} of {r['chunks']} pieces of the alignment fell back "
                                    "to word times and spread dictionary phones (alignment_fallbacks)")
    else:
        r = force_align(audio, words)
    miss = _speech_in_silence(audio, r["words"])
    info["speech_outside_words"] = round(miss, 3)
    if miss > MISMATCH_SPEECH_IN_SILENCE:
        raise AlignmentError(f"{miss:.0%} of the speech lies outside the aligned words")
    info["words"] = [list(w) for w in r["words"]]
    info["oov"] = r["oov"]
    if r["phones"] is not None:
        info["source"] = label
        return clean_intervals(r["phones"], duration)
    info["source"] = label + "_words"
    info["warnings"].append("phone-level alignment failed: word times, dictionary phones spread evenly")
    return clean_intervals(spread_word_phones(r["words"], pronounce), duration)


def spoken_word_times(words: list, duration: float) -> list[tuple[float, float, str]]:
    """ASR words as written ("15th,", "D.C.") -> spoken dictionary words with times: a written word
    that reads as several shares its interval equally; times clipped to [0, duration], in order."""
    out: list[tuple[float, float, str]] = []
    t = 0.0
    for s, e, written in words:
        spoken = normalize_words(written)
        if not spoken:
            continue
        s = min(max(float(s), t), duration)
        e = min(max(float(e), s), duration)
        step = (e - s) / len(spoken)
        out += [(s + i * step, s + (i + 1) * step, w) for i, w in enumerate(spoken)]
        t = e
    return out


def phonemes_for_audio(audio_16k: np.ndarray, transcript: str | None = None,
                       textgrid: str | os.PathLike | None = None, asr: str | AsrChoice | None = None,
                       asr_model: str | os.PathLike | None = None) -> tuple[list, dict]:
    """Phone intervals [(start s, end s, label in PHONES)] tiling [0, len / SAMPLE_RATE], and an info dict
    {"source", "warnings", "words", "oov", "text", "asr", "asr_confidence", "asr_text", ...}.

    asr: the recogniser when there is no transcript (or it does not match the speech): "whisper",
    "pocketsphinx", None (Whisper when installed) or a pdgs.phonemes.asr.AsrChoice; asr_model: a
    faster-whisper model folder instead of the packaged tiny.en."""
    audio = np.asarray(audio_16k, np.float32)
    duration = audio.size / SAMPLE_RATE
    info: dict = {"source": None, "warnings": [], "words": [], "oov": {}}
    if textgrid is not None:
        tiers = read_textgrid(textgrid)
        tier = phone_tier(tiers, str(textgrid))
        try:
            ivs = clean_intervals(list(tier.intervals), duration)
        except ValueError as exc:
            raise PdgsError(f"{textgrid}: tier {tier.name!r}: {exc}") from None
        info["source"] = "textgrid"
        info["tier"] = tier.name
        return ivs, info
    if transcript is not None:
        words = normalize_words(transcript)
        info["text"] = " ".join(words)
        if not words:
            info["warnings"].append("the transcript has no words: recognising the speech instead")
        else:
            try:
                ivs = _align_text(audio, words, duration, info, "forced_alignment")
                return ivs, info
            except AlignmentError as exc:
                info["warnings"].append(f"alignment failure: the transcript does not match"
                                        f" the speech ({exc}); falling back to recognition")
    choice = asr if isinstance(asr, AsrChoice) else choose_asr(asr, asr_model)
    info["warnings"] += list(choice.warnings)
    result = transcribe(audio, choice)
    words = spoken_word_times(result.words, duration)
    conf, min_conf = result.confidence, ASR_MIN_CONFIDENCE[choice.backend]
    info["asr"] = {**choice.describe(), "confidence": round(conf, 3), "min_confidence": min_conf,
                   "seconds": round(result.seconds, 3), "n_words": len(words), "aligner": "pocketsphinx"}
    info["asr_confidence"] = round(conf, 3)
    info["asr_text"] = result.extra["text"]
    if choice.backend == "whisper":
        english = bool(words) and conf >= ENGLISH_MIN_CONFIDENCE
        info["language_check"] = {"likely_english": english, "detected_from": "whisper tiny.en word probability",
                                  "confidence": round(conf, 3), "min_confidence": ENGLISH_MIN_CONFIDENCE}
        if not english:
            info["warnings"].append(
                f"the English recogniser understands little of the speech (confidence {conf:.2f} < "
                f"{ENGLISH_MIN_CONFIDENCE}): it may not be English (the phone models are English) or be "
                "unclear; its phonemes and lip sync are approximate")
    if words and conf >= min_conf:
        try:
            return _align_text(audio, [w for _, _, w in words], duration, info, "asr_alignment", words), info
        except AlignmentError as exc:
            if choice.backend == "whisper":  # its word times are good to ~0.2 s: better than free phones
                info["warnings"].append(f"aligning the recognised words failed ({exc}): Whisper's word "
                                        "times, dictionary phones spread evenly")
                info["source"] = "asr_words"
                info["words"] = [list(w) for w in words]
                return clean_intervals(spread_word_phones(words, pronounce), duration), info
            info["warnings"].append(f"aligning the recognised text failed ({exc})")
    else:
        info["warnings"].append(f"ASR confidence {conf:.2f} < {min_conf}: using phone recognition")
    info["source"] = "phone_recognition"
    info["words"] = [list(w) for w in words]
    return clean_intervals(recognize_phones(audio), duration), info
