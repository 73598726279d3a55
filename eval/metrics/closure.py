"""Lip closure on the phone track: do the lips close on /p b m/, rest closed in pauses, open on open
vowels? Torch-free, pure numpy (mediapipe only in `track_frames`). Definitions: docs/metrics.md.

Usage:

    from pdgs.eval.metrics.closure import closure_stats, lip_measures, track_frames

    # from 478-point mesh landmarks in pixels [T, 478, 2] (or [T, 478, 3]: z ignored), e.g. a
    # dataset's track/landmarks.npy or mediapipe on rendered frames:
    gap, width = lip_measures(landmarks)          # [T] each; NaN where a frame has no face
    # or straight from RGB uint8 frames [T, H, W, 3] (mediapipe face mesh, one clip in order):
    gap, width = track_frames(frames)
    stats = closure_stats(gap, ds.phone_intervals, fps=25, width=width)
    stats["closure_rate"], stats["median_segment_min"], stats["rest_gap"], ...

`intervals` are `(start_s, end_s, label)` as in `Dataset.phone_intervals` (`(label, start_s, end_s)`
is accepted too); labels are normalised through `pdgs.phonemes.phone_to_id` (stress digits, other
tools' silences). Frame t of the track shows the time [t / fps, (t + 1) / fps), centre
(t + 0.5) / fps. Every statistic is a float or a `NotComputed(reason)`; `n_segments` is an int.
"""

from __future__ import annotations

import math

import numpy as np

from pdgs.eval.metrics.result import NotComputed
from pdgs.pauses import frames_centred_in as _centred
from pdgs.pauses import rest_frames as _rest_frames
from pdgs.phonemes import OPEN_VOWELS, id_to_phone, phone_to_id
from pdgs.timebase import FPS

UPPER_INNER, LOWER_INNER = 13, 14  # mediapipe mesh: mid inner lip, upper and lower
MOUTH_CORNERS = (61, 291)  # mediapipe mesh: outer mouth corners
EYE_OUTER = (33, 263)  # mediapipe mesh: outer eye corners (rigid face scale for the mouth width)

CLOSED_BELOW = 0.06  # a bilabial segment is closed when its minimum gap is below this
BILABIAL = ("P", "B", "M")
SILENCE = ("SIL", "SP")
ROUNDED = ("UW", "OW", "W")
SPREAD = ("IY", "IH", "EH")
STAT_KEYS = ("closure_rate", "n_segments", "median_segment_min", "rest_gap", "open_vowel_gap",
             "rounding_ratio", "lip_jitter")


def _points(landmarks) -> np.ndarray:
    pts = np.asarray(landmarks, np.float64)
    if pts.ndim != 3 or pts.shape[1] < 468 or pts.shape[2] not in (2, 3):
        raise ValueError(f"landmarks must be mediapipe mesh points [T, 478, 2|3], got {pts.shape}")
    return pts[..., :2]


def _dist(pts: np.ndarray, a: int, b: int) -> np.ndarray:
    return np.linalg.norm(pts[:, a] - pts[:, b], axis=1)


def lip_gap(landmarks) -> np.ndarray:
    """Inner-lip gap over mouth width [T]: |p13 - p14| / |p61 - p291| from mesh points [T, 478, 2|3]."""
    pts = _points(landmarks)
    with np.errstate(invalid="ignore", divide="ignore"):
        return _dist(pts, UPPER_INNER, LOWER_INNER) / _dist(pts, *MOUTH_CORNERS)


def mouth_width(landmarks) -> np.ndarray:
    """Mouth width over the outer-eye-corner distance [T]: |p61 - p291| / |p33 - p263| (scale-free)."""
    pts = _points(landmarks)
    with np.errstate(invalid="ignore", divide="ignore"):
        return _dist(pts, *MOUTH_CORNERS) / _dist(pts, *EYE_OUTER)


def lip_measures(landmarks) -> tuple[np.ndarray, np.ndarray]:
    """(gap [T], width [T]) as `lip_gap` and `mouth_width`."""
    return lip_gap(landmarks), mouth_width(landmarks)


def track_frames(frames, video: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Mediapipe face mesh (refined, one face) over RGB uint8 frames [T, H, W, 3] (or an iterable of
    [H, W, 3]) -> (gap [T], width [T]), NaN where no face is found. `video=True`: the frames are one
    clip in order (tracked across frames); False detects each frame alone (unrelated frames)."""
    return lip_measures(track_meshes(frames, video))


def track_meshes(frames, video: bool = True) -> np.ndarray:
    """The face mesh of each frame as `track_frames` finds it -> [T, 478, 2] float pixels, NaN rows
    where no face is found."""
    from pdgs.eval.metrics.landmarks import MediapipeLips

    meshes = []
    with MediapipeLips(video=video) as tracker:
        for rgb in frames:
            m = tracker.mesh(rgb)
            meshes.append(np.full((478, 2), np.nan) if m is None else m)
    return np.stack(meshes) if meshes else np.zeros((0, 478, 2))


def _normalised(intervals) -> list[tuple[float, float, str]]:
    out = []
    for iv in intervals:
        a, b, c = iv
        start, end, label = (b, c, a) if isinstance(a, str) else (a, b, c)
        out.append((float(start), float(end), id_to_phone(phone_to_id(str(label)))))
    return out


def window_intervals(intervals, start_s: float, end_s: float) -> list[tuple[float, float, str]]:
    """The intervals overlapping [start_s, end_s), clipped to it and shifted so that start_s is 0."""
    out = []
    for a, b, lab in intervals:
        if b > start_s and a < end_s:
            out.append((max(a, start_s) - start_s, min(b, end_s) - start_s, lab))
    return out


def _overlapping(start: float, end: float, fps: float, n: int, widen: int = 0) -> np.ndarray:
    """Frames whose time span [t / fps, (t + 1) / fps) overlaps [start, end), widened by `widen`
    frames on each side, clipped to [0, n)."""
    first = math.floor(start * fps + 1e-9)
    last = max(first, math.ceil(end * fps - 1e-9) - 1)
    if first >= n or last < 0:  # the interval itself is off the track
        return np.zeros(0, int)
    return np.arange(max(0, first - widen), min(n, last + widen + 1))


def _centre_frame(start: float, end: float, fps: float, n: int) -> int | None:
    """The frame showing the interval's midpoint, or None when that is outside the track."""
    t = math.floor((start + end) / 2 * fps)
    return t if 0 <= t < n else None


def _median(values, what: str) -> float | NotComputed:
    v = np.asarray(values, np.float64)
    v = v[np.isfinite(v)]
    return float(np.median(v)) if len(v) else NotComputed(what)


def segment_minimum_frames(gap, intervals, fps: float = FPS) -> list[tuple[str, int | None]]:
    """Per P/B/M interval, in order: (its label, the frame of the minimum finite gap over the frames
    overlapping it widened by one frame on each side); None where none of those frames has a face
    (or the interval is off the track)."""
    g = np.asarray(gap, np.float64).reshape(-1)
    out = []
    for start, end, label in _normalised(intervals):
        if label not in BILABIAL:
            continue
        idx = _overlapping(start, end, fps, len(g), widen=1)
        idx = idx[np.isfinite(g[idx])] if len(idx) else idx
        out.append((label, int(idx[np.argmin(g[idx])]) if len(idx) else None))
    return out


def segment_minima(gap, intervals, fps: float = FPS) -> np.ndarray:
    """Per P/B/M interval: the minimum finite gap over the frames overlapping it widened by one frame
    on each side (`segment_minimum_frames`); NaN where none of those frames has a face."""
    g = np.asarray(gap, np.float64).reshape(-1)
    return np.array([np.nan if k is None else g[k] for _, k in segment_minimum_frames(g, intervals, fps)],
                    np.float64)


def centre_frames(intervals, labels, fps: float, n: int) -> list[tuple[str, int]]:
    """Per interval labelled one of `labels`, in order: (its label, the frame showing its midpoint),
    leaving out intervals whose midpoint is off the track [0, n)."""
    out = []
    for a, b, lab in _normalised(intervals):
        t = _centre_frame(a, b, fps, n) if lab in labels else None
        if t is not None:
            out.append((lab, t))
    return out


def rest_frames(intervals, fps: float, n: int) -> list[np.ndarray]:
    """Per SIL / SP interval of at least pdgs.pauses.REST_MIN_SECONDS, in order: the frames [k] centred in it
    with REST_TRIM_SECONDS left out at each end (where `rest_gap` measures), clipped to [0, n)
    (pdgs.pauses.rest_frames, on intervals in either order)."""
    return _rest_frames(_normalised(intervals), fps, n)


def lip_jitter(gap, intervals, fps: float = FPS) -> float | NotComputed:
    """Median over the speech frames (centred in an interval that is not SIL / SP, both neighbours
    with a face) of |g_t - (g_t-1 + g_t+1) / 2|: how far each frame's gap leaves the line through its
    neighbours. A mouth that flutters open and shut from frame to frame inside a vowel scores high;
    the real speaker's value is the reference (a closure between two vowels scores too, as in speech)."""
    g = np.asarray(gap, np.float64).reshape(-1)
    n = len(g)
    if n < 3:
        return NotComputed("no speech frame with a face on both sides")
    speech = np.zeros(n, bool)
    for a, b, lab in _normalised(intervals):
        if lab not in SILENCE:
            speech[_centred(a, b, fps, n)] = True
    second = np.abs(g[1:-1] - 0.5 * (g[:-2] + g[2:]))  # NaN where any of the three has no face
    return _median(second[speech[1:-1]], "no speech frame with a face on both sides")


def closure_stats(gap, intervals, fps: float = FPS, width=None) -> dict:
    """The closure statistics of one lip-gap track [T] (`lip_gap`) on its phone intervals:
    closure_rate       share of P/B/M segments (with a face) whose `segment_minima` < CLOSED_BELOW
    n_segments         how many segments were measured (int)
    median_segment_min median of those minima
    rest_gap           median gap over the frames centred in SIL/SP intervals of >= 1 s, 0.2 s left
                       out at each end (NotComputed where the speech has no such silence)
    open_vowel_gap     median gap at the centre frames of the OPEN_VOWELS intervals
    rounding_ratio     median `mouth_width` at the centre frames of UW OW W over that of IY IH EH
                       (lower is rounder; NotComputed without `width`)
    lip_jitter         `lip_jitter`: the frame-to-frame flutter of the gap in speech."""
    g = np.asarray(gap, np.float64).reshape(-1)
    n = len(g)
    ivs = _normalised(intervals)
    mins = segment_minima(g, ivs, fps)
    mins = mins[np.isfinite(mins)]
    s: dict = {"n_segments": int(len(mins))}
    if len(mins):
        s["closure_rate"] = float(np.mean(mins < CLOSED_BELOW))
        s["median_segment_min"] = float(np.median(mins))
    else:
        s["closure_rate"] = s["median_segment_min"] = NotComputed("no /p b m/ segment with a face")
    rest = rest_frames(ivs, fps, n)
    rest = np.concatenate(rest) if rest else np.zeros(0, int)
    s["rest_gap"] = _median(g[rest], "no silence of 1 s or more with a face")
    def at(labels):
        return np.array([t for _, t in centre_frames(ivs, labels, fps, n)], int)

    s["open_vowel_gap"] = _median(g[at(OPEN_VOWELS)], "no open vowel with a face")
    if width is None:
        s["rounding_ratio"] = NotComputed("no mouth width given")
    else:
        w = np.asarray(width, np.float64).reshape(-1)
        if w.shape != g.shape:
            raise ValueError(f"width [{len(w)}] does not match the gap track [{n}]")
        rounded = _median(w[at(ROUNDED)], "no UW OW W with a face")
        spread = _median(w[at(SPREAD)], "no IY IH EH with a face")
        if isinstance(rounded, NotComputed):
            s["rounding_ratio"] = rounded
        elif isinstance(spread, NotComputed) or spread <= 0:
            s["rounding_ratio"] = spread if isinstance(spread, NotComputed) else NotComputed("zero width")
        else:
            s["rounding_ratio"] = rounded / spread
    s["lip_jitter"] = lip_jitter(g, ivs, fps)
    return {k: s[k] for k in STAT_KEYS}
