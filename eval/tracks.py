"""The real frames' tracks a bundle is evaluated with: one rule for pdgs-eval's test split and its
closure ladder. Shapes: [T, 4, 4] head -> camera poses, T the dataset's frames."""

from __future__ import annotations

import numpy as np


def real_poses(bundle, ds) -> np.ndarray:
    """[T, 4, 4] float32: the dataset frames' real head poses as the bundle's run refined them on
    its renders (trainer/head_track.py: its tracks.npz), or the dataset's own where the bundle's
    track is not one pose per dataset frame."""
    if len(bundle.head_pose) == ds.n_frames:
        return np.asarray(bundle.head_pose, np.float32)
    return np.asarray(ds.head_pose, np.float32)
