"""Phone intervals in the dataset's vocabulary: cleaning aligner output into a tiling of [0, duration],
spreading word phones when only word times are known, and the frame-centre token rule."""

from __future__ import annotations

import numpy as np

from pdgs.phonemes.vocab import SIL, SP, normalize_phone, phone_to_id
from pdgs.timebase import FPS

Interval = tuple[float, float, str]
SHORT_PAUSE_S = 0.2  # a silence shorter than this between two phones is a short pause (SP)


def clean_intervals(raw: list[Interval], duration: float) -> list[Interval]:
    """Normalise labels, clip to [0, duration], fill holes with SIL, merge neighbours with the same
    silence label and turn short inner silences into SP. Result tiles [0, duration] in order."""
    items = []
    for s, e, lab in sorted(raw, key=lambda x: (x[0], x[1])):
        s, e = max(0.0, float(s)), min(duration, float(e))
        if e - s <= 1e-6:
            continue
        items.append((s, e, normalize_phone(lab)))
    out: list[Interval] = []
    t = 0.0
    for s, e, lab in items:
        s = max(s, t)
        if e - s <= 1e-6:
            continue
        if s > t + 1e-6:
            out.append((t, s, SIL))
        out.append((s, e, lab))
        t = e
    if duration > t + 1e-6:
        out.append((t, duration, SIL))
    merged: list[Interval] = []
    for s, e, lab in out:
        if merged and lab in (SIL, SP) and merged[-1][2] in (SIL, SP):
            merged[-1] = (merged[-1][0], e, SIL)
        else:
            merged.append((s, e, lab))
    for i in range(1, len(merged) - 1):
        s, e, lab = merged[i]
        if lab in (SIL, SP):
            merged[i] = (s, e, SP if e - s < SHORT_PAUSE_S else SIL)
    if not merged:
        merged = [(0.0, duration, SIL)]
    return merged


def spread_word_phones(words: list[Interval], pronounce) -> list[Interval]:
    """Word-level fallback: each word's dictionary phones share its interval equally."""
    out = []
    for s, e, w in words:
        phones = pronounce(w)[0] or ["AH"]
        step = (e - s) / len(phones)
        out += [(s + i * step, s + (i + 1) * step, p) for i, p in enumerate(phones)]
    return out


def tokens_for_frames(intervals: list[Interval], n_frames: int, fps: float = FPS) -> np.ndarray:
    """Phone id per video frame, shape [n_frames] int16: the interval that contains the frame's centre
    time (t + 0.5) / fps (intervals are half-open [start, end)); SIL where none does."""
    tokens = np.full(n_frames, phone_to_id(SIL), np.int16)
    if not intervals or n_frames == 0:
        return tokens
    centres = (np.arange(n_frames) + 0.5) / fps
    starts = np.array([s for s, _, _ in intervals])
    ends = np.array([e for _, e, _ in intervals])
    ids = np.array([phone_to_id(lab) for _, _, lab in intervals], np.int16)
    k = np.searchsorted(starts, centres, side="right") - 1
    ok = (k >= 0) & (centres < ends[np.clip(k, 0, None)])
    tokens[ok] = ids[k[ok]]
    return tokens
