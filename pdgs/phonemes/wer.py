"""Word error rate: the word-level edit distance (substitutions + deletions + insertions) over the
reference length, on spoken words (pdgs.phonemes.g2p.normalize_words of both texts)."""

from __future__ import annotations


def edit_distance(ref: list[str], hyp: list[str]) -> int:
    """Levenshtein distance between two word lists."""
    prev = list(range(len(hyp) + 1))
    for i, r in enumerate(ref, 1):
        cur = [i] + [0] * len(hyp)
        for j, h in enumerate(hyp, 1):
            cur[j] = min(prev[j] + 1, cur[j - 1] + 1, prev[j - 1] + (r != h))
        prev = cur
    return prev[-1]


def word_error_rate(reference: str, hypothesis: str) -> tuple[int, int]:
    """(word errors, reference words) of two texts, after spelling numbers and abbreviations out."""
    from pdgs.phonemes.g2p import normalize_words
    ref, hyp = normalize_words(reference), normalize_words(hypothesis)
    return edit_distance(ref, hyp), len(ref)
