"""PSNR by region of the frame, where the avatar's realism is won or lost (issue 11): the mouth, the
torso and neck below the face, and the band along the person's silhouette.

Masks at the evaluation size R, from the dataset's own per-frame masks and lip landmarks (the real
frame's, so that every avatar is scored on the same pixels):
  mouth  the box around the 40 lip landmarks widened by a quarter of the mouth width on each side
         (pdgs.mouth_box, the box of the trainer's loss.mouth_weight)
  torso  the person mask outside the face hull dilated by 2 % of R (neck, shoulders, clothes;
         pdgs.torso_mask, also the trainer's torso refinement)
  edge   the band of EDGE_BAND_PX pixels on either side of the person mask's edge (silhouette, plate)
  eyes   the box around the real frame's eye contours and eyebrows (the 52 mediapipe points of
         upper_face.UPPER_FACE_IDS) widened by a quarter of its height on every side: lids, brows
         and the skin between them (empty where the caller gives no face points)

`eyes_closed_psnr` scores the eyes box on the frames whose lids the blink track calls closed
(>= pdgs.lids.BLINK_CLOSED, as the trainer's loss.blink_frame_weight): what a blink looks like, a few per
cent of the frames, which the mean over all frames does not show.

Besides each region's PSNR (how bad the error is there), its share of the squared error summed over
all pixels of all frames (how much of the frame's error lies there: where a gain in full-frame PSNR
must come from). The regions overlap (the band crosses the torso), so the shares need not sum to 1.
"""

from __future__ import annotations

import cv2
import numpy as np

from pdgs.eval.metrics.image import psnr, squared_error
from pdgs.lids import BLINK_CLOSED
from pdgs.mouth_box import MOUTH_MARGIN, mouth_box
from pdgs.torso_mask import THRESHOLD, torso_mask

REGIONS = ("mouth", "torso", "edge", "eyes")
EDGE_BAND_PX = 6
EYES_MARGIN = 0.25  # of the eye-and-brow box's height, on every side


def mouth_mask(lips: np.ndarray, size: int, margin: float = MOUTH_MARGIN) -> np.ndarray:
    """[R, R] bool: the box around lip points lips [L, 2] (pixels), pdgs.mouth_box."""
    x0, y0, x1, y1 = mouth_box(lips, size, margin)
    m = np.zeros((size, size), bool)
    m[y0:y1, x0:x1] = True
    return m


def edge_band(person: np.ndarray, width: int = EDGE_BAND_PX) -> np.ndarray:
    """[R, R] bool: pixels within `width` px of the person mask's edge, on either side."""
    m = (person >= THRESHOLD).astype(np.uint8)
    k = np.ones((2 * width + 1, 2 * width + 1), np.uint8)
    return cv2.dilate(m, k) != cv2.erode(m, k)


def eyes_mask(points: np.ndarray | None, size: int, margin: float = EYES_MARGIN) -> np.ndarray:
    """[R, R] bool: the box around eye and brow points [P, 2] (pixels) widened by `margin` of its
    height on every side, clipped to the frame; all False for points None."""
    m = np.zeros((size, size), bool)
    if points is None:
        return m
    p = np.asarray(points, np.float64)
    (x0, y0), (x1, y1) = p.min(0), p.max(0)
    pad = margin * (y1 - y0)
    c0, r0 = (max(0, int(np.floor(v - pad))) for v in (x0, y0))
    c1, r1 = (min(size, int(np.ceil(v + pad)) + 1) for v in (x1, y1))
    m[r0:r1, c0:c1] = True
    return m


def region_masks(person: np.ndarray, face: np.ndarray, lips: np.ndarray,
                 eyes: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """Uint8 person and face masks [R, R], lip points [L, 2] and eye and brow points [P, 2] (or
    None) at that size -> {region: [R, R] bool}."""
    size = person.shape[0]
    return {"mouth": mouth_mask(lips, size), "torso": torso_mask(person, face), "edge": edge_band(person),
            "eyes": eyes_mask(eyes, size)}


def region_psnr(frames, real, masks: list[dict[str, np.ndarray]]) -> dict[str, float | None]:
    """Mean over frames of the PSNR in each region (frames where a region is empty are left out;
    None when it is empty in all)."""
    out = {}
    for name in REGIONS:
        vals = [psnr(a, b, m[name]) for a, b, m in zip(frames, real, masks, strict=True) if m[name].any()]
        out[name] = float(np.mean(vals)) if vals else None
    return out


def error_share(frames, real, masks: list[dict[str, np.ndarray]]) -> dict[str, float | None]:
    """Per region: its pixels' squared error summed over all frames over the frames' whole squared
    error (uint8 or float frames [H, W, 3], in [0, 1]; None when no frame differs)."""
    total, inside = 0.0, dict.fromkeys(REGIONS, 0.0)
    for a, b, m in zip(frames, real, masks, strict=True):
        se = squared_error(a, b)  # [H, W]
        total += float(se.sum())
        for name in REGIONS:
            inside[name] += float(se[m[name]].sum())
    return {name: (v / total if total > 0 else None) for name, v in inside.items()}


def eyes_closed_psnr(frames, real, masks: list[dict[str, np.ndarray]], blink) -> float | None:
    """Mean eyes-box PSNR over the frames with blink [T] >= BLINK_CLOSED (None: no such frame
    with an eyes box)."""
    vals = [psnr(a, b, m["eyes"]) for a, b, m, w in zip(frames, real, masks, blink, strict=True)
            if w >= BLINK_CLOSED and m["eyes"].any()]
    return float(np.mean(vals)) if vals else None
