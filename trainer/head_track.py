"""The head pose track refined on the avatar's own renders, as the torso's is (trainer/torso.py).

The tracked head poses (mediapipe's landmarks, fitted and smoothed by pdgs-prepare) leave the head
about 0.6 px off the real frame at 256 (median over the Obama clip's test frames, ECC on the head
region of the render of the tracked motion), and the error of a misplaced head is its outline: the
hair against the plate, the ears, the jaw line. Each refinement pass renders every frame with its
tracked motion, measures the pixel similarity (rotation, scale, shift) that brings the render's head
onto the real frame (ECC over the head region above the nose, `residual_warp`, reduced to a similarity), and moves
the frame's pose by the rigid motion that makes that similarity about the head centre:

  - a roll about the camera's optical axis by the similarity's angle (exact in the pixels),
  - the head centre moved to the depth Z / s (the similarity's scale s),
  - and along x, y so that the centre's pixel lands where the similarity takes it.

A point at the centre's depth then moves by the similarity exactly; the head's own depth (a few cm
against a metre) moves the rest a few per cent off (tests/trainer/test_head_track.py: under 8 %
of the correction's size for a 20 cm head at 0.9 m). Every frame, test frames
included, is refined: the test split is rendered with its real head poses, measured on its frames
as pdgs-prepare measured the rest (field.md: "rendered with that segment's real head poses").

Shapes: poses [T, 4, 4] head -> camera [R | t], warps [T, 2, 3] (real(x) = rendered(W x)),
intrinsics K [3, 3], centre [3] (head coordinates, metres). Torch-free.
"""

from __future__ import annotations

import cv2
import numpy as np

from pdgs.torso_mask import torso_mask

HEAD_DILATE = 0.015  # of the frame size: the head region takes in this much of the plate around it (its outline)


def head_mask(person: np.ndarray, face: np.ndarray, y0: int | None, nose_row: float | None = None) -> np.ndarray:
    """uint8 masks [S, S] -> [S, S] uint8 (255 in): the person without the torso below row y0 (the
    head, the hair and the neck above the chin row; pdgs.torso_mask), dilated by HEAD_DILATE x S so
    that its outline against the plate counts, and above `nose_row` only (the frame's subnasale: the
    mouth and the jaw move with the articulation, not with the pose; a first run that measured them
    too scaled the head with the jaw and opened the rendered lips). y0 None: the person outside the
    torso mask; nose_row None: no cut."""
    torso = torso_mask(person, face)
    if y0 is not None:
        torso[:y0] = False
    head = (person >= 128) & ~torso
    k = max(1, int(round(HEAD_DILATE * person.shape[0]))) * 2 + 1
    out = cv2.dilate(head.astype(np.uint8) * 255, np.ones((k, k), np.uint8))
    if nose_row is not None:
        out[max(0, int(np.ceil(nose_row))):] = 0
    return out


def similarity_of(warp: np.ndarray) -> tuple[float, float]:
    """The pixel map M = W^-1 of a warp W [2, 3] (real(x) = rendered(W x): M takes the rendered
    content to where it belongs) reduced to a similarity -> (scale s, angle phi radians): the
    nearest s Rot(phi) to M's linear part."""
    m = np.linalg.inv(np.vstack([np.asarray(warp, np.float64), [0.0, 0.0, 1.0]]))
    a, b = (m[0, 0] + m[1, 1]) / 2, (m[1, 0] - m[0, 1]) / 2
    return float(np.hypot(a, b)), float(np.arctan2(b, a))


def corrected_pose(pose: np.ndarray, warp: np.ndarray, intrinsics: np.ndarray, centre: np.ndarray) -> np.ndarray:
    """pose [4, 4] head -> camera moved by the rigid motion C [4, 4] that makes the warp's similarity
    about the head centre (module text) -> C pose [4, 4] float64, still rigid."""
    pose, k = np.asarray(pose, np.float64), np.asarray(intrinsics, np.float64)
    w = np.vstack([np.asarray(warp, np.float64), [0.0, 0.0, 1.0]])
    s, phi = similarity_of(warp)
    h = pose[:3, :3] @ np.asarray(centre, np.float64) + pose[:3, 3]  # the centre, camera space
    pix = k @ (h / h[2])
    target = np.linalg.inv(w) @ pix  # where the centre's pixel belongs
    c, n = np.cos(phi), np.sin(phi)
    roll = np.array([[c, -n, 0.0], [n, c, 0.0], [0.0, 0.0, 1.0]])
    depth = h[2] / s
    moved = np.linalg.inv(k) @ target * depth  # the centre back-projected at its new depth
    out = np.eye(4)
    out[:3, :3] = roll
    out[:3, 3] = moved - roll @ h
    return out @ pose


def centre_shift(warp: np.ndarray, size: int) -> float:
    """How far (px) a warp W [2, 3] moves the centre of a [size, size] frame: a pass's residual."""
    c = np.array([size / 2, size / 2, 1.0])
    return float(np.linalg.norm(np.asarray(warp, np.float64) @ c - c[:2]))


def corrected_poses(poses: np.ndarray, warps: np.ndarray, intrinsics: np.ndarray, centre: np.ndarray) -> np.ndarray:
    """[T, 4, 4] poses each moved by its frame's warp (`corrected_pose`) -> [T, 4, 4] float32."""
    return np.stack([corrected_pose(p, w, intrinsics, centre)
                     for p, w in zip(np.asarray(poses), np.asarray(warps), strict=True)]).astype(np.float32)
