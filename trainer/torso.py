"""The torso's own motion (issue 11): how far the shoulders and clothes below the chin moved in each
frame since the seeding frame, measured on the dataset's frames, as the camera-space translation that
the static Gaussians follow (each by 1 - its follow weight; docs/training.md "Posing").

The head pose does not carry it: on the shared Obama clip the collar moves by up to 15 px (of 256)
against the seeding frame while the head turns and sways, and static Gaussians averaged over all
those positions blur the collar and let the shirt show at the neck.

Measure, per frame t (numpy and OpenCV, no torch):
  band     the rows from the clip's median chin row (mediapipe point 152) to the bottom; fewer than
           MIN_BAND x S rows: no torso to measure, all zeros
  image    the grey frame times its person mask, over the band (the plate is still, the person's
           silhouette moves with the body; cutting the face hull out measured worse: its moving
           edge wins the correlation)
  shift    cv2.phaseCorrelate(image of the seeding frame, image of t) under a Hann window: (du, dv)
           px, frame t's content moved right and down by that; frames whose correlation peak is
           weaker than MIN_RESPONSE take their neighbours' (linear interpolation)
  smooth   a running median over 2 x SMOOTH + 1 frames (tracking noise, not the body's motion)
  metres   (du z / fx, dv z / fy, 0) at the seeding frame's head depth z (where the static Gaussians
           were seeded), camera coordinates
"""

from __future__ import annotations

import cv2
import numpy as np

CHIN = 152  # mediapipe face mesh: the chin's lowest point
MIN_BAND = 0.08  # of the frame size: a thinner band has no torso to measure
MIN_RESPONSE = 0.05  # phase correlation peaks weaker than this are not trusted
SMOOTH = 2  # running median half width, frames
THRESHOLD = 128  # mask pixels >= this are in


def band_start(chin_rows: np.ndarray, size: int) -> int | None:
    """The first row of the torso band from the chin rows [T] (pixels); None when too thin."""
    y0 = min(size, max(0, int(np.floor(np.median(np.asarray(chin_rows, np.float64))))))
    return y0 if size - y0 >= MIN_BAND * size else None


def torso_image(frame: np.ndarray, person: np.ndarray, y0: int) -> np.ndarray:
    """frame [S, S, 3] uint8, person mask [S, S] uint8 -> [S - y0, S] float32: the grey person
    below row y0 (the plate black)."""
    grey = frame.astype(np.float32).mean(-1) / 255.0
    return (grey * (person >= THRESHOLD))[y0:]


def image_shifts(images, reference: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Band images (an iterable of [H, W] float32) against the reference band -> (shifts [T, 2] px
    (du, dv): the image's content moved right / down by that, peak responses [T])."""
    window = cv2.createHanningWindow((reference.shape[1], reference.shape[0]), cv2.CV_32F)
    shifts, responses = [], []
    for img in images:
        (du, dv), response = cv2.phaseCorrelate(reference, img, window)
        shifts.append((du, dv))
        responses.append(response)
    return np.asarray(shifts, np.float64).reshape(-1, 2), np.asarray(responses, np.float64)


def clean_shifts(shifts: np.ndarray, responses: np.ndarray, smooth: int = SMOOTH) -> np.ndarray:
    """[T, 2] shifts: weak peaks (responses [T] < MIN_RESPONSE) interpolated from the trusted
    frames, then a running median of 2 smooth + 1 frames (edges: the window shrinks)."""
    shifts = np.array(shifts, np.float64)
    good = np.asarray(responses) >= MIN_RESPONSE
    if not good.any():
        return np.zeros_like(shifts)
    t = np.arange(len(shifts))
    for c in range(shifts.shape[1]):
        shifts[:, c] = np.interp(t, t[good], shifts[good, c])
    out = np.empty_like(shifts)
    for i in range(len(shifts)):
        out[i] = np.median(shifts[max(0, i - smooth):i + smooth + 1], axis=0)
    return out


def torso_track(ds, reference_frame: int) -> np.ndarray:
    """The dataset's torso motion since `reference_frame` -> [T, 3] float32 camera-space metres
    (zeros when the frames show no torso below the chin)."""
    size = int(ds.size)
    n = int(ds.n_frames)
    y0 = band_start(np.asarray(ds.landmarks)[:, CHIN, 1], size)
    if y0 is None:
        return np.zeros((n, 3), np.float32)

    def band(t):
        return torso_image(ds.frame(t), ds.mask("person", t), y0)

    shifts, responses = image_shifts((band(t) for t in range(n)), band(reference_frame))
    px = clean_shifts(shifts, responses)
    px = px - px[reference_frame]  # the seeding frame is where the static Gaussians are
    cam = ds.camera(reference_frame)
    z = float(np.asarray(ds.head_pose)[reference_frame][2, 3])
    return np.stack([px[:, 0] * z / cam.fx, px[:, 1] * z / cam.fy, np.zeros(n)], 1).astype(np.float32)
