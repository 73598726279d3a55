"""The torso's motion since the seeding frame, as the trainer and the player share it: per frame a
camera-space affine map [A | s] [3, 4] of the static Gaussians' means, x -> A x + s
(trainer/torso.py measures it; docs/bundle-format.md). Bundles and checkpoints written before the
affine kept a translation s [3] alone; `as_motion` reads both."""

from __future__ import annotations

import numpy as np


def identity_track(n: int) -> np.ndarray:
    """[n, 3, 4] float32: the torso where it was seeded in every frame ([I | 0])."""
    return np.tile(np.eye(3, 4, dtype=np.float32), (n, 1, 1))


def as_motion(torso) -> np.ndarray:
    """[..., 3] a translation s, or [..., 3, 4] the affine [A | s] -> [..., 3, 4] float64."""
    t = np.asarray(torso, np.float64)
    if t.ndim >= 2 and t.shape[-2:] == (3, 4):
        return t
    if t.shape[-1:] != (3,):
        raise ValueError(f"a torso motion is [..., 3] or [..., 3, 4], got shape {t.shape}")
    out = np.broadcast_to(np.eye(3, 4), t.shape[:-1] + (3, 4)).copy()
    out[..., 3] = t
    return out
