"""Forced alignment of long speech in pieces: pocketsphinx's alignment search holds every frame of
one utterance, and its memory grows faster than the length (10 minutes in one pass peaked at
9.4 GB; 40 s pieces stay near the short-clip cost). The recogniser's word times say where to cut:
in the widest pause between words near each piece's end, never inside a word."""

from __future__ import annotations

import numpy as np

from pdgs.phonemes.g2p import pronounce
from pdgs.phonemes.intervals import spread_word_phones
from pdgs.phonemes.sphinx import AlignmentError, force_align
from pdgs.timebase import SAMPLE_RATE

CHUNK_SECONDS = 40.0   # longest piece aligned in one pass
SEARCH_SECONDS = 10.0  # the cut is the widest pause in the last this-many seconds of a piece


def cut_points(words: list[tuple[float, float, str]], duration: float, chunk_s: float = CHUNK_SECONDS,
               search_s: float = SEARCH_SECONDS) -> list[float]:
    """Times (s) in pauses between consecutive words (start, end, word) that cut [0, duration] into
    pieces of at most about `chunk_s`: the widest pause in each piece's last `search_s`, else the
    last pause in the piece, else (one word longer than a piece) the first pause after it."""
    pauses = [(0.5 * (words[j][1] + max(words[j + 1][0], words[j][1])), words[j + 1][0] - words[j][1])
              for j in range(len(words) - 1)]  # (midpoint, width)
    cuts: list[float] = []
    start = 0.0
    while duration - start > chunk_s:
        inside = [p for p in pauses if start < p[0] <= start + chunk_s]
        late = [p for p in inside if p[0] > start + chunk_s - search_s]
        if late:
            cut = max(late, key=lambda p: (p[1], p[0]))[0]
        elif inside:
            cut = inside[-1][0]
        else:
            after = [p for p in pauses if p[0] > start]
            if not after:
                break
            cut = after[0][0]
        cuts.append(cut)
        start = cut
    return cuts


def align_in_chunks(audio_16k: np.ndarray, words: list[tuple[float, float, str]],
                    chunk_s: float = CHUNK_SECONDS) -> dict:
    """force_align piece by piece, cut between the recogniser's timed words [(start, end, word)].

    -> force_align's {"words", "phones", "oov"} in whole-file seconds, plus "chunks" (the piece
    count) and "warnings": a piece whose word pass fails keeps the recogniser's word times and
    dictionary phones spread evenly; a piece whose phone pass fails, its aligned word times so."""
    audio = np.asarray(audio_16k, np.float32)
    duration = audio.size / SAMPLE_RATE
    edges = [0.0, *cut_points(words, duration, chunk_s), duration]
    out_words, out_phones, oov, warnings = [], [], {}, []
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        piece = [w for w in words if a <= 0.5 * (w[0] + w[1]) < b or (b == duration and 0.5 * (w[0] + w[1]) >= b)]
        if not piece:
            continue
        seg = audio[int(round(a * SAMPLE_RATE)):int(round(b * SAMPLE_RATE))]
        try:
            r = force_align(seg, [w for _, _, w in piece])
        except AlignmentError as exc:
            warnings.append(f"{a:.1f}-{b:.1f} s: alignment failed ({exc}): recognised word times, "
                            "dictionary phones spread evenly")
            out_words += piece
            out_phones += spread_word_phones(piece, pronounce)
            continue
        oov.update(r["oov"])
        aligned = [(s + a, e + a, w) for s, e, w in r["words"]]
        out_words += aligned
        if r["phones"] is None:
            warnings.append(f"{a:.1f}-{b:.1f} s: phone-level alignment failed: word times, dictionary "
                            "phones spread evenly")
            out_phones += spread_word_phones(aligned, pronounce)
        else:
            out_phones += [(max(s + a, a), min(e + a, b), p) for s, e, p in r["phones"]]  # pads clipped
    return {"words": out_words, "phones": out_phones or None, "oov": oov, "chunks": len(edges) - 1,
            "warnings": warnings}
