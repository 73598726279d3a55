"""The speaker's rest frames: which frames the neutral face (the canonical avatar, zero deformation)
is taken from. A person who stops speaking usually closes the lips, so the neutral is the face in
pauses with closed lips, not the median of a speaking (half open) face; without such pauses, the
frames with the smallest lip gap. Torch-free, numpy only."""

from __future__ import annotations

import numpy as np

from pdgs.trainer.prepare.track import runs

UPPER_INNER, LOWER_INNER = 13, 14  # mediapipe mesh: mid inner lip, upper and lower
MOUTH_CORNERS = (61, 291)  # mediapipe mesh: outer mouth corners
CLOSED_BELOW = 0.06  # lip gap over mouth width below which the lips count as closed (as pdgs-eval)
QUIET_DB = 30.0  # a frame is quiet when its level is this far below the speech level
MIN_PAUSE_S = 0.3  # quiet runs shorter than this are not pauses (stop closures, gaps between words)
MIN_REST_FRAMES = 8  # fewer closed pause frames than this: fall back to the smallest lip gaps
FALLBACK_SHARE = 0.05  # the fallback takes this share of all frames (at least MIN_REST_FRAMES)


def lip_gap(points: np.ndarray) -> np.ndarray:
    """Inner-lip gap over mouth width [T], |p13 - p14| / |p61 - p291|, from mesh points [T, 478, 2|3]
    (only u, v are used: the measure of docs/metrics.md)."""
    def pt(i):  # one point's u, v [T, 2]: no float64 copy of all 478
        return np.asarray(points[:, i, :2], np.float64)

    gap = np.linalg.norm(pt(UPPER_INNER) - pt(LOWER_INNER), axis=1)
    width = np.linalg.norm(pt(MOUTH_CORNERS[0]) - pt(MOUTH_CORNERS[1]), axis=1)
    return gap / np.maximum(width, 1e-9)


def frame_levels(audio: np.ndarray, n_frames: int) -> np.ndarray:
    """Level in dB [T] of each frame's audio samples (frame t owns samples [N/T t, N/T (t+1)))."""
    a = np.asarray(audio, np.float64)
    spf = max(1, len(a) // max(1, n_frames))
    a = np.pad(a[: spf * n_frames], (0, max(0, spf * n_frames - len(a))))
    return 10.0 * np.log10(np.mean(a.reshape(n_frames, spf) ** 2, axis=1) + 1e-10)


def pause_frames(levels: np.ndarray, fps: float) -> np.ndarray:
    """bool [T]: frames in pauses, i.e. runs of at least MIN_PAUSE_S of frames QUIET_DB below the
    speech level (the 95th percentile of the frame levels)."""
    quiet = levels < np.percentile(levels, 95) - QUIET_DB
    out = np.zeros(len(levels), bool)
    for a, b in runs(quiet):
        if (b - a + 1) / fps >= MIN_PAUSE_S - 1e-9:
            out[a:b + 1] = True
    return out


def rest_frames(gap: np.ndarray, pauses: np.ndarray) -> tuple[np.ndarray, str]:
    """(frame ids, source) of the rest face: the closed-lip frames (gap < CLOSED_BELOW) inside pauses
    when there are at least MIN_REST_FRAMES of them ("closed_pauses"), else the FALLBACK_SHARE of
    frames with the smallest gap ("smallest_gap")."""
    gap = np.asarray(gap, np.float64)
    ok = np.isfinite(gap)
    closed = np.nonzero(pauses & ok & (gap < CLOSED_BELOW))[0]
    if len(closed) >= MIN_REST_FRAMES:
        return closed, "closed_pauses"
    k = min(int(ok.sum()), max(MIN_REST_FRAMES, int(round(FALLBACK_SHARE * len(gap)))))
    order = np.argsort(np.where(ok, gap, np.inf), kind="stable")
    return np.sort(order[:max(1, k)]), "smallest_gap"
