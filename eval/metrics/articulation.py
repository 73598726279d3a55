"""Articulation metrics from mouth tracks: inner-lip opening, the closure error on bilabial frames
(/p/, /b/, /m/ must close the lips: a "leaky" mouth shows here long before it moves LMD) and the
correlation of the rendered opening with the real one."""

from __future__ import annotations

import numpy as np

from pdgs.eval.metrics.landmarks import MP_LOWER_INNER, MP_UPPER_INNER, lips_column
from pdgs.eval.metrics.result import NotComputed
from pdgs.phonemes import BILABIALS, phone_to_id


def bilabial_token_ids() -> tuple[int, ...]:
    """Vocabulary ids of /p/, /b/, /m/ (pdgs.phonemes)."""
    return tuple(phone_to_id(p) for p in BILABIALS)


def mouth_opening(points: np.ndarray) -> np.ndarray:
    """Inner-lip gap [T] in pixels, |p13 - p14|, from mediapipe lip points [T, 40, 2] (MP_LIPS order);
    NaN where the points are NaN."""
    pts = np.asarray(points, np.float64)
    if pts.ndim != 3 or pts.shape[1:] != (40, 2):
        raise ValueError(f"mediapipe lip points must be [T, 40, 2], got {pts.shape}")
    up, lo = lips_column(MP_UPPER_INNER), lips_column(MP_LOWER_INNER)
    return np.linalg.norm(pts[:, up] - pts[:, lo], axis=1)


def _pair(a, b) -> tuple[np.ndarray, np.ndarray]:
    a, b = np.asarray(a, np.float64).reshape(-1), np.asarray(b, np.float64).reshape(-1)
    if a.shape != b.shape:
        raise ValueError(f"opening tracks differ in length: {a.shape[0]} vs {b.shape[0]}")
    return a, b


def closure_error(rendered_open: np.ndarray, real_open: np.ndarray, tokens: np.ndarray,
                  bilabial_ids: tuple[int, ...] | None = None) -> float | NotComputed:
    """Mean |gap_rendered - gap_real| (units of the inputs, pixels from `mouth_opening`) over the frames
    whose phoneme token [T] is a bilabial (default ids: /p/, /b/, /m/) and both gaps are finite."""
    r, g = _pair(rendered_open, real_open)
    tok = np.asarray(tokens).reshape(-1)
    if tok.shape != r.shape:
        raise ValueError(f"tokens [{tok.shape[0]}] do not match the opening tracks [{r.shape[0]}]")
    ids = bilabial_token_ids() if bilabial_ids is None else tuple(bilabial_ids)
    sel = np.isin(tok, ids) & np.isfinite(r) & np.isfinite(g)
    if not sel.any():
        return NotComputed("no bilabial (/p/ /b/ /m/) frame with a mouth in both videos")
    return float(np.abs(r[sel] - g[sel]).mean())


def opening_correlation(rendered_open: np.ndarray, real_open: np.ndarray) -> float | NotComputed:
    """Pearson correlation of two opening tracks [T] over the frames where both are finite."""
    r, g = _pair(rendered_open, real_open)
    ok = np.isfinite(r) & np.isfinite(g)
    r, g = r[ok], g[ok]
    if len(r) < 3:
        return NotComputed("fewer than 3 frames with a mouth in both videos")
    r, g = r - r.mean(), g - g.mean()
    den = np.sqrt((r * r).sum() * (g * g).sum())
    if den == 0:
        return NotComputed("an opening track is constant (correlation undefined)")
    return float((r * g).sum() / den)
