"""Upper-face motion: how far the motion model moves the eyes and brows, beside how far the
speaker's own tracked face moved them. Torch-free, pure numpy. Definitions: docs/metrics.md.

A motion model that hears a voice it was not trained on can move the brows and lids well beyond
anything the speaker did (a constant offset of the features drives the expression stream), which
renders as a restless upper face and, where the Gaussians were never trained that far, as blotches
around the eyes. The lip measures do not see it.

Usage:

    from pdgs.eval.metrics.upper_face import upper_face_motion

    # deform [T, V, 3]: the model's per-frame deformation of the proxy mesh (mediapipe numbering,
    # metres in the head frame, 0 = the canonical face), or the dataset's tracked residuals
    mm = upper_face_motion(deform)    # median over frames of the mean |D| over the eye/brow points, mm

The points: mediapipe's eye contours and eyebrows (FACEMESH_LEFT_EYE | RIGHT_EYE | LEFT_EYEBROW |
RIGHT_EYEBROW; fixed mesh indices, listed in UPPER_FACE_IDS). The median over frames leaves out
the blinks (a few per cent of the frames) of a tracked face.
"""

from __future__ import annotations

import numpy as np

from pdgs.eval.metrics.result import NotComputed

# mediapipe face mesh: the 16 points of each eye contour and the 10 of each eyebrow
RIGHT_EYE = (33, 7, 163, 144, 145, 153, 154, 155, 133, 246, 161, 160, 159, 158, 157, 173)
LEFT_EYE = (263, 249, 390, 373, 374, 380, 381, 382, 362, 466, 388, 387, 386, 385, 384, 398)
RIGHT_EYEBROW = (46, 53, 52, 65, 55, 70, 63, 105, 66, 107)
LEFT_EYEBROW = (276, 283, 282, 295, 285, 300, 293, 334, 296, 336)
UPPER_FACE_IDS = np.array(sorted(RIGHT_EYE + LEFT_EYE + RIGHT_EYEBROW + LEFT_EYEBROW), np.int64)  # [52]


def upper_face_track(deform) -> np.ndarray:
    """[T] mean |D| (mm) over the UPPER_FACE_IDS points of deform [T, V, 3] (metres)."""
    d = np.asarray(deform, np.float64)
    if d.ndim != 3 or d.shape[2] != 3 or d.shape[1] <= UPPER_FACE_IDS.max():
        raise ValueError(f"deform must be [T, V >= {UPPER_FACE_IDS.max() + 1}, 3], got {d.shape}")
    return np.linalg.norm(d[:, UPPER_FACE_IDS], axis=-1).mean(1) * 1000.0


def upper_face_motion(deform) -> float | NotComputed:
    """Median over frames of `upper_face_track` (mm); NotComputed without a frame."""
    if deform is None:
        return NotComputed("no deformation of the mesh for these frames")
    track = upper_face_track(deform)
    track = track[np.isfinite(track)]
    if not len(track):
        return NotComputed("no frame")
    return float(np.median(track))
