"""The speaker's pause face, shipped in the bundle for the player's rest in pauses (pdgs.pauses):
the mean tracked motion over the training video's short pauses; the silence face, the mean over its
silences of a second or more; and the per-vertex mask of what rests (the mouth and lower face; the
eyes and brows go on with the motion model, blinks included).

Shapes: residuals [T, V, 3] (tracked mesh motion, metres, head coordinates), audio [S] (16 kHz),
intervals [(start s, end s, label)] (the dataset's phone track), frames [N] int (the training
frames), neutral [V, 3] -> rest_face [V, 3], silence_face [V, 3], rest_mask [V] float32. Torch-free.
"""

from __future__ import annotations

import numpy as np

from pdgs.pauses import LONG_PAUSE_FRAMES, pause_runs, rest_frames
from pdgs.trainer.prepare.topology import N_MESH, SUBNASALE, eye_distance

EDGE_FRAMES = 3  # frames left out at each end of a pause (the lips still closing or already opening)
MIN_FRAMES = 8  # fewer pause frames than this: no pause face (the closed-lip neutral)
MASK_BAND = 0.25  # the mask falls from 1 at the subnasale to 0 this far above it (x the eye distance)


def pause_frames(audio: np.ndarray, n_frames: int, frames: np.ndarray) -> np.ndarray:
    """The frames [M] of `frames` inside a short pause (pdgs.pauses: >= QUIET_FRAMES quiet frames and
    under LONG_PAUSE_FRAMES) of audio, EDGE_FRAMES off each end: where the speaker holds a pause face."""
    inside = np.zeros(n_frames, bool)
    for start, end in pause_runs(audio, n_frames):
        if end - start < LONG_PAUSE_FRAMES:
            inside[start + EDGE_FRAMES:end - EDGE_FRAMES] = True
    frames = np.asarray(frames, np.int64)
    return frames[inside[frames]]


def pause_face_of(residuals: np.ndarray, audio: np.ndarray, frames: np.ndarray) -> tuple[np.ndarray, dict]:
    """-> (rest_face [V, 3] float32, {"frames": how many made it}): the mean tracked motion over the
    pause frames (`pause_frames`) among `frames`; zeros (the closed-lip neutral) with fewer than
    MIN_FRAMES of them."""
    residuals = np.asarray(residuals)
    sel = pause_frames(audio, len(residuals), frames)
    if len(sel) < MIN_FRAMES:
        return np.zeros(residuals.shape[1:], np.float32), {"frames": 0}
    return np.asarray(residuals[sel], np.float64).mean(0).astype(np.float32), {"frames": int(len(sel))}


def silence_face_of(residuals: np.ndarray, intervals, fps: float, frames: np.ndarray) -> tuple[np.ndarray | None, dict]:
    """-> (silence_face [V, 3] float32 or None, {"frames": how many made it}): the mean tracked motion
    over the frames of `frames` inside the phone track's silences of a second or more, their ends left
    out (pdgs.pauses.rest_frames: where pdgs-eval measures the speaker's rest gap); None with fewer
    than MIN_FRAMES of them (the player then holds the pause face in such silences too). A speaker
    may breathe through parted lips between phrases and close them when silent for longer
    (docs/training.md "The silence face")."""
    residuals = np.asarray(residuals)
    frames = np.asarray(frames, np.int64)
    inside = np.zeros(len(residuals), bool)
    for f in rest_frames(intervals, fps, len(residuals)):
        inside[f] = True
    sel = frames[inside[frames]]
    if len(sel) < MIN_FRAMES:
        return None, {"frames": 0}
    return np.asarray(residuals[sel], np.float64).mean(0).astype(np.float32), {"frames": int(len(sel))}


def rest_mask_of(neutral: np.ndarray) -> np.ndarray:
    """[V] float32 in [0, 1]: 1 at and below the subnasale (lips, jaw, chin, lower cheeks: the
    articulation stream's vertices), falling linearly to 0 at MASK_BAND eye distances above it, 0 on
    the eyes, brows and the iris points. Head coordinates: y grows downwards (topology.articulation_ids)."""
    neutral = np.asarray(neutral, np.float64)
    eye = eye_distance(neutral)
    above = neutral[SUBNASALE, 1] - neutral[:, 1]  # > 0 above the subnasale
    mask = np.clip(1.0 - above / (MASK_BAND * eye), 0.0, 1.0)
    mask[N_MESH:] = 0.0
    return mask.astype(np.float32)


UPPER_FACE_GAIN = 0.5  # the share of the motion model's upper face motion (about the speaking mean) played


def check_upper_face_gain(gain: float) -> float:
    """The command lines' `--upper-face-gain`: gain, or one PdgsError line when it lies outside [0, 1]."""
    from pdgs.errors import PdgsError

    if not 0.0 <= gain <= 1.0:
        raise PdgsError(f"--upper-face-gain must lie in [0, 1], got {gain}")
    return gain


def motion_gain_of(rest_mask: np.ndarray, upper_face_gain: float = UPPER_FACE_GAIN) -> np.ndarray:
    """[V] float32 in [0, 1]: the factor on the motion model's deformation of each vertex about the
    speaking mean (motion_mean_of), as the player applies it (before the blink shape and the rest in
    pauses): 1 where the face rests (rest_mask 1: lips, jaw, chin, lower cheeks), `upper_face_gain`
    on the eyes, brows and forehead (rest_mask 0), linear between. The audio says little about the
    brows and lids: on held-out speech the model's upper face moves the right way and too far, and
    half of its motion lies nearer the real face than all of it or none (docs/training.md "The
    upper face on new speech")."""
    if not 0.0 <= upper_face_gain <= 1.0:
        raise ValueError(f"the upper face gain must lie in [0, 1], got {upper_face_gain}")
    mask = np.asarray(rest_mask, np.float32)
    return (mask + (1.0 - mask) * np.float32(upper_face_gain)).astype(np.float32)


def motion_mean_of(residuals: np.ndarray, frames: np.ndarray) -> np.ndarray:
    """[V, 3] float32: the mean tracked deformation over the training `frames` (residuals [T, V, 3]),
    where the gain pulls the model's motion to: the speaking face's mean, not the rest face the
    neutral is (on the Obama clip the brows sit up to 1.8 mm from it on average while he speaks)."""
    return np.asarray(residuals, np.float64)[np.asarray(frames)].mean(0).astype(np.float32)
