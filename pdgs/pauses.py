"""Pauses in speech, and how the face rests in them: one rule for the player (offline and live) and
for the export, which takes the speaker's own pause face from the training video with it.

A frame is quiet when its own 640 samples are below -50 dBFS or QUIET_BELOW_DB under the speech
level (the 95th percentile of the frame levels: the whole clip's offline, the last 30 s live; a
recording's noise floor is not silence), or, where the recording's noise floor (the 10th
percentile) sits higher than that, within FLOOR_MARGIN_DB of the floor but never closer than
MIN_BELOW_DB to the speech (a phone in a room: pauses 20 dB under the speech); a run of at least
QUIET_FRAMES quiet frames is a pause. Where the frames' phonemes are known, only the pause's silent
frames (SIL / SP) rest: a stop's closure is quiet too, and the /b/ that ends a pause must close.
A person between two phrases keeps the face they pause with (some speakers part their lips there);
one silent for longer closes the mouth. So in a pause the mouth eases to the speaker's pause face
(the rest face, `rest_face` of the bundle: zero = the closed-lip neutral when the speaker has no
pauses to learn it from); in a pause of SILENCE_FRAMES or more to the face the speaker holds in
their own silences of REST_MIN_SECONDS or more (`silence_face` of the bundle, where the training
video has such silences: `rest_frames`; else the pause face goes on); and in a pause of
LONG_PAUSE_FRAMES or more to the closed neutral, by REST_EASE of the way per frame (offline starting
before the speech resumes, as people open to speak; live as the quiet frames come).

Shapes: audio [S] float (16 kHz), T frames; weights [T] float32 in [0, 1].
"""

from __future__ import annotations

import math

import numpy as np

from pdgs.phonemes import SIL, SP, id_to_phone, phone_to_id
from pdgs.timebase import FPS, SAMPLES_PER_FRAME

QUIET_DBFS = -50.0
QUIET_BELOW_DB = 28.0
FLOOR_MARGIN_DB = 4.0
MIN_BELOW_DB = 15.0
QUIET_FRAMES = 12  # 0.48 s: a breath between phrases is not a pause
LONG_PAUSE_FRAMES = 38  # 1.52 s: from here on the mouth closes instead of holding the pause face
REST_MIN_SECONDS = 1.0  # a silence this long is a rest (pdgs-eval's rest gap; the bundle's silence face)
REST_TRIM_SECONDS = 0.2  # left out at each end of such a silence (the lips are still moving there)
SILENCE_FRAMES = round(REST_MIN_SECONDS * FPS)  # 25: from here on a pause holds the silence face
REST_EASE = 0.5
LEVELS_BEFORE_RELATIVE = 25  # a second of frame levels before the relative rule applies


def frame_levels_db(audio: np.ndarray, n_frames: int) -> np.ndarray:
    """Level in dBFS [T] of each frame's own 640 samples (silence past the end)."""
    a = np.zeros(n_frames * SAMPLES_PER_FRAME, np.float64)
    x = np.asarray(audio, np.float64)[: a.size]
    a[: x.size] = x
    return 10.0 * np.log10(np.mean(a.reshape(n_frames, SAMPLES_PER_FRAME) ** 2, axis=1) + 1e-20)


def quiet_below(levels_db: np.ndarray) -> float:
    """The level under which a frame is quiet, from the levels of the speech heard (dBFS)."""
    if len(levels_db) < LEVELS_BEFORE_RELATIVE:
        return QUIET_DBFS
    speech, floor = (float(p) for p in np.percentile(levels_db, [95, 10]))
    return max(QUIET_DBFS, speech - QUIET_BELOW_DB, min(floor + FLOOR_MARGIN_DB, speech - MIN_BELOW_DB))


def pause_runs(audio: np.ndarray, n_frames: int) -> list[tuple[int, int]]:
    """[start, end) frame ranges of the pauses: runs of >= QUIET_FRAMES quiet frames."""
    levels = frame_levels_db(audio, n_frames)
    quiet = np.concatenate([levels < quiet_below(levels), [False]])
    out, start = [], None
    for t, q in enumerate(quiet):
        if q and start is None:
            start = t
        elif not q and start is not None:
            if t - start >= QUIET_FRAMES:
                out.append((start, t))
            start = None
    return out


def ease_step(w: float, target: float) -> float:
    """One frame of the rest ease: REST_EASE of the way to target, snapped once within 0.02."""
    w += REST_EASE * (target - w)
    return target if abs(w - target) < 0.02 else w


def eased(targets: np.ndarray) -> np.ndarray:
    """[T] float32: targets in {0, 1} eased both ways (the max of a forward and a backward ease from
    1), so a 0-run is reached after it starts and left before it ends."""
    def ease(values):
        out, w = np.empty(len(values)), 1.0
        for i, v in enumerate(values):
            out[i] = w = ease_step(w, v)
        return out

    targets = np.asarray(targets, np.float64)
    return np.maximum(ease(targets), ease(targets[::-1])[::-1]).astype(np.float32)


def silent_token(tokens) -> np.ndarray:
    """bool [T]: the frames whose phoneme token is a silence (SIL or SP)."""
    return np.isin(np.asarray(tokens), [phone_to_id(SIL), phone_to_id(SP)])


def frames_centred_in(start: float, end: float, fps: float, n: int) -> np.ndarray:
    """Frames [k] int of a track [0, n) whose centre (t + 0.5) / fps lies in [start, end) seconds."""
    first = max(0, math.ceil(start * fps - 0.5 - 1e-9))
    last = min(n - 1, math.ceil(end * fps - 0.5 - 1e-9) - 1)
    return np.arange(first, last + 1) if last >= first else np.zeros(0, np.int64)


def rest_frames(intervals, fps: float, n: int) -> list[np.ndarray]:
    """Per SIL / SP interval [(start s, end s, label)] of at least REST_MIN_SECONDS, in order: the
    frames [k] centred in it with REST_TRIM_SECONDS left out at each end, clipped to [0, n): where the
    speaker rests (pdgs-eval's rest gap measures there; the export takes the silence face there)."""
    silent = {SIL, SP}
    return [frames_centred_in(a + REST_TRIM_SECONDS, b - REST_TRIM_SECONDS, fps, n)
            for a, b, lab in intervals
            if id_to_phone(phone_to_id(str(lab))) in silent and b - a >= REST_MIN_SECONDS - 1e-9]


def rest_weights(audio: np.ndarray, n_frames: int, tokens=None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(move [T], hold [T], silence [T]) float32 in [0, 1]: move is 1 where the avatar moves and 0 in
    pauses (with tokens [T]: on the pauses' silent frames only); silence is 0 except in pauses of >=
    SILENCE_FRAMES, where the silence face takes the pause face's place; hold is 1 except in pauses
    of >= LONG_PAUSE_FRAMES, where both give way to the closed neutral. All eased (`eased`)."""
    move, hold, loud = np.ones(n_frames), np.ones(n_frames), np.ones(n_frames)
    speech = np.zeros(n_frames, bool) if tokens is None else ~silent_token(tokens)
    for start, end in pause_runs(audio, n_frames):
        move[start:end] = np.where(speech[start:end], 1.0, 0.0)
        if end - start >= SILENCE_FRAMES:
            loud[start:end] = 0.0
        if end - start >= LONG_PAUSE_FRAMES:
            hold[start:end] = 0.0
    return eased(move), eased(hold), (1.0 - eased(loud)).astype(np.float32)


def rest_blend(deform: np.ndarray, move, hold, rest_face: np.ndarray, rest_mask: np.ndarray,
               silence=0.0, silence_face: np.ndarray | None = None) -> np.ndarray:
    """The deformation the player shows [T, V, 3] (or one frame [V, 3] with scalar weights): on each
    vertex, by its rest_mask m [V] (1 on the mouth and lower face, 0 on the eyes and brows, which go
    on blinking), D + m (1 - move) (hold R - D), R = (1 - silence) rest_face + silence silence_face
    (rest_face [V, 3]; silence_face [V, 3], None: the rest face)."""
    d = np.asarray(deform, np.float32)
    move = np.asarray(move, np.float32)
    hold = np.asarray(hold, np.float32)
    silence = np.asarray(silence, np.float32)
    if d.ndim == 3:
        move, hold, silence = (np.broadcast_to(w, d.shape[:1])[:, None, None] for w in (move, hold, silence))
    face = np.asarray(rest_face, np.float32)
    if silence_face is not None:
        face = face + silence * (np.asarray(silence_face, np.float32) - face)
    k = np.asarray(rest_mask, np.float32)[:, None] * (1.0 - move)
    return (d + k * (hold * face - d)).astype(np.float32)
