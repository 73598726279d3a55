"""The real frames' tracks a bundle is evaluated with, and its motion model on a window of the clip:
one rule for pdgs-eval's test split and its closure ladder. Shapes: [T, 4, 4] head -> camera poses,
T the dataset's frames."""

from __future__ import annotations

import numpy as np

from pdgs.timebase import SAMPLES_PER_FRAME


def real_poses(bundle, ds) -> np.ndarray:
    """[T, 4, 4] float32: the dataset frames' real head poses as the bundle's run refined them on
    its renders (trainer/head_track.py: its tracks.npz), or the dataset's own where the bundle's
    track is not one pose per dataset frame."""
    if len(bundle.head_pose) == ds.n_frames:
        return np.asarray(bundle.head_pose, np.float32)
    return np.asarray(ds.head_pose, np.float32)


def with_tracked_part(model: np.ndarray, tracked: np.ndarray, lower: np.ndarray, part: str) -> np.ndarray:
    """The model's deformation model [T, V, 3] with one half of the face taken from the tracked one
    tracked [T, V, 3], by lower [V] in [0, 1] (the bundle's `rest_mask`: 1 on the lips, jaw and chin,
    0 on the eyes, brows and forehead, linear between, the split the player's upper-face gain uses):
    part "upper" -> model x lower + tracked x (1 - lower); part "lower" -> the other way round. How
    much of the motion model's cost on the test split each half holds (pdgs-eval's
    `psnr_face_tracked_upper` / `_lower`)."""
    w = np.asarray(lower, np.float32)[None, :, None]
    if part == "upper":
        w = 1.0 - w
    elif part != "lower":
        raise ValueError(f"part must be 'upper' or 'lower', got {part!r}")
    return (np.asarray(model, np.float32) * (1.0 - w) + np.asarray(tracked, np.float32) * w).astype(np.float32)


def model_on_clip(model, ds, first: int, end: int) -> tuple[np.ndarray, np.ndarray]:
    """The motion model (player.motion.MotionModel) on the dataset's frames [first, end) ->
    (deform [end - first, V, 3], gate [end - first]) float32, with the clip's audio, phones and blinks
    around the window as its context: the model runs on up to `model.history` frames before and
    `model.lookahead` after (clamped to the clip) and the window is kept. A held-out window of a clip
    is evaluated as the field does (features of the whole audio track, windowed per frame) and as a
    user hears it (the speech goes on across the split): its first and last frames are not cut off
    from the speech around them. Only audio-derived inputs and the blink track cross the window's edge,
    never a frame's image. The face rests in the speech's pauses, as pdgs-play shows it."""
    lo, hi = max(0, first - model.history), min(ds.n_frames, end + model.lookahead)
    audio = ds.audio()[lo * SAMPLES_PER_FRAME:hi * SAMPLES_PER_FRAME]
    deform, gate = model.run(np.asarray(ds.features)[lo:hi], np.asarray(ds.phone_tokens)[lo:hi].astype(np.int64),
                             np.asarray(ds.blink)[lo:hi], audio=audio)
    return deform[first - lo:end - lo], gate[first - lo:end - lo]
