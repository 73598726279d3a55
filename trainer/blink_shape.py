"""The speaker's blink as a blendshape, shipped in the bundle: the tracked motion of the eye region
per unit of the blink signal (a least-squares slope over the training frames) and the mean blink it
is centred on. The player adds (blink_t - blink_mean) x blink_shape to the motion model's
deformation (player/motion.py; the model already gives the mean eyelids), so the eyes close as the
blink track says even where the motion model learned little of it (its blink input moves the
eyelids of the shipped avatars by 0.2 mm against the 7 mm of a real blink).

Shapes: residuals [T, V, 3] (tracked mesh motion, metres, head coordinates), blink [T] in [0, 1],
frames [N] int (the training frames), neutral [V, 3] -> blink_shape [V, 3] float32, blink_mean
float. Torch-free.
"""

from __future__ import annotations

import numpy as np

from pdgs.trainer.prepare.topology import EYELIDS, eye_distance

EYE_RADIUS = 0.3  # vertices within this many eye distances of an eye centre take the full slope ...
EYE_FALLOFF = 0.15  # ... falling to none this much further out
MIN_BLINK_STD = 0.05  # a blink signal varying less than this over the frames: no blink to learn


def eye_mask(neutral: np.ndarray) -> np.ndarray:
    """[V] float32 in [0, 1]: 1 around each eye (EYE_RADIUS eye distances of the mean of its lid and
    corner points), falling linearly to 0 over EYE_FALLOFF; the mouth and jaw are far outside."""
    neutral = np.asarray(neutral, np.float64)
    eye = eye_distance(neutral)
    centres = np.stack([neutral[list(lid)].mean(0) for lid in EYELIDS])  # [2, 3]
    dist = np.linalg.norm(neutral[:, None] - centres[None], axis=2).min(1) / eye
    return np.clip(1.0 - (dist - EYE_RADIUS) / EYE_FALLOFF, 0.0, 1.0).astype(np.float32)


def blink_shape_of(residuals: np.ndarray, blink: np.ndarray, frames: np.ndarray,
                   neutral: np.ndarray) -> tuple[np.ndarray, dict]:
    """-> (blink_shape [V, 3] float32, {"frames", "blink_mean", "lid_closing_mm"}): per vertex the
    slope of the tracked motion on the blink signal over `frames`, times the eye mask, and the mean
    blink there; zeros (and mean 0) when the blink signal hardly varies (std < MIN_BLINK_STD).
    lid_closing_mm: how much nearer the upper and lower lid come at blink 1 than at blink 0 (mean
    of both eyes)."""
    frames = np.asarray(frames, np.int64)
    b = np.asarray(blink, np.float64)[frames]
    v = np.asarray(residuals).shape[1]
    if len(frames) < 2 or b.std() < MIN_BLINK_STD:
        return np.zeros((v, 3), np.float32), {"frames": 0, "blink_mean": 0.0, "lid_closing_mm": 0.0}
    r = np.asarray(residuals, np.float64)[frames].reshape(len(frames), -1)
    bc = b - b.mean()
    slope = (bc @ (r - r.mean(0))) / (bc @ bc)  # [V * 3]
    shape = (slope.reshape(v, 3) * eye_mask(neutral)[:, None]).astype(np.float32)
    neutral = np.asarray(neutral, np.float64)
    closing = [np.linalg.norm(neutral[up] - neutral[lo]) - np.linalg.norm(neutral[up] + shape[up] - neutral[lo]
                                                                            - shape[lo])
               for up, lo, _, _ in EYELIDS]
    return shape, {"frames": int(len(frames)), "blink_mean": float(b.mean()),
                   "lid_closing_mm": round(1000 * float(np.mean(closing)), 2)}
