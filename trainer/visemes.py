"""The speaker's closed lips, for the closure blend of the motion generator (motion.closure_blend):
the mean tracked motion of the lip/jaw vertices on the training frames whose phoneme is /p b m/ and
whose tracked lips, seen through the frame's camera, are among the most closed of them.

Shapes: neutral [V, 3], residuals [T, V, 3] (tracked mesh motion, metres), tokens [T] int, frames
[N] int (the training frames), articulation_ids [L] -> closure pose [L, 3] float32.
"""

from __future__ import annotations

import numpy as np

from pdgs.errors import PdgsError

UPPER_INNER, LOWER_INNER = 13, 14  # mediapipe mesh: inner-lip midpoints (the closure measure's)
MOUTH_CORNERS = (61, 291)  # mediapipe mesh: mouth corners (the gap's scale)
CLOSED_SHARE = 1 / 6  # the most closed sixth of the /p b m/ frames makes the pose ...
MIN_FRAMES = 4  # ... and at least this many of them


def relative_gaps(meshes: np.ndarray) -> np.ndarray:
    """Inner-lip gap over mouth width [N] of meshes [N, V, 3] (in 3-D, head coordinates) or of their
    projections [N, V, 2] (pixels: the closure measure's lip gap, pdgs.eval.metrics.closure.lip_gap)."""
    gap = np.linalg.norm(meshes[:, UPPER_INNER] - meshes[:, LOWER_INNER], axis=1)
    width = np.linalg.norm(meshes[:, MOUTH_CORNERS[0]] - meshes[:, MOUTH_CORNERS[1]], axis=1)
    return gap / np.maximum(width, 1e-9)


def seen_gaps(meshes: np.ndarray, frames: np.ndarray, project) -> np.ndarray:
    """The lip gap [N] of meshes [N, V, 3] seen through their frames' cameras, as the closure measure
    reads it on a frame: project(t, vertices [V, 3]) -> pixels [V, 2]."""
    return relative_gaps(np.stack([project(int(t), m) for t, m in zip(frames, meshes, strict=True)]))


def closure_pose_of(neutral: np.ndarray, residuals: np.ndarray, tokens: np.ndarray, frames: np.ndarray,
                    articulation_ids: np.ndarray, bilabial_ids, project=None) -> tuple[np.ndarray, dict]:
    """-> (closure pose [L, 3] float32, {"frames": how many made it, "gap": their median relative gap}).

    project(t, vertices [V, 3]) -> pixels [V, 2] (`Dataset.project`): the frames are ranked by the gap of
    their mesh seen through their own camera, as the closure measure sees lips on a frame (in 3-D the
    lower lip sits behind the upper one when closed, so the 3-D gap of a closed mouth is not small);
    without it by the 3-D gap."""
    frames = np.asarray(frames)
    sel = frames[np.isin(np.asarray(tokens)[frames], list(bilabial_ids))]
    if sel.size == 0:
        raise PdgsError("motion.closure_blend needs /p b m/ in the training frames, and this clip has none "
                        "(train with --set motion.closure_blend=0)")
    res = np.asarray(residuals, np.float64)[sel]
    meshes = np.asarray(neutral, np.float64)[None] + res
    if project is None:
        gaps = relative_gaps(meshes)
    else:
        gaps = seen_gaps(meshes, sel, project)
    n = min(len(sel), max(MIN_FRAMES, round(CLOSED_SHARE * len(sel))))
    keep = np.argsort(gaps, kind="stable")[:n]
    pose = res[keep][:, np.asarray(articulation_ids)].mean(0)
    return pose.astype(np.float32), {"frames": int(n), "gap": round(float(np.median(gaps[keep])), 4)}
