"""Per-frame masks (person from selfie segmentation, face hull and mouth interior from landmarks) and
the static background plate (median over sampled frames where the person is absent, rest inpainted)."""

from __future__ import annotations

import cv2
import numpy as np

from .topology import INNER_LIP_RING, N_MESH


class PersonSegmenter:
    def __init__(self):
        import mediapipe as mp
        self._seg = mp.solutions.selfie_segmentation.SelfieSegmentation(model_selection=1)

    def person(self, rgb: np.ndarray) -> np.ndarray:
        """[H, W] uint8, 255 = person."""
        m = self._seg.process(rgb).segmentation_mask
        return (np.clip(m, 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)

    def close(self):
        self._seg.close()


def face_mask(lm2d: np.ndarray, size: int) -> np.ndarray:
    """[S, S] uint8 convex hull of the 468 mesh points."""
    m = np.zeros((size, size), np.uint8)
    hull = cv2.convexHull(np.round(lm2d[:N_MESH]).astype(np.int32))
    cv2.fillConvexPoly(m, hull, 255, lineType=cv2.LINE_8)
    return m


def mouth_mask(lm2d: np.ndarray, size: int) -> np.ndarray:
    """[S, S] uint8 inside the inner-lip polygon (empty when the lips touch)."""
    m = np.zeros((size, size), np.uint8)
    cv2.fillPoly(m, [np.round(lm2d[INNER_LIP_RING]).astype(np.int32)], 255, lineType=cv2.LINE_8)
    return m


def background_plate(frames: list[np.ndarray], person: list[np.ndarray]) -> tuple[np.ndarray, float]:
    """RGB [S, S, 3] uint8 and the share of pixels that had to be inpainted.

    Per pixel the median over the sampled frames where the (dilated) person mask is off; pixels
    covered in every sample are filled by cv2.inpaint (Telea)."""
    stack = np.stack(frames).astype(np.float32)  # [N, S, S, 3], N is bounded by the caller
    kernel = np.ones((9, 9), np.uint8)
    off = np.stack([cv2.dilate(p, kernel) < 64 for p in person])  # [N, S, S]
    stack[~off] = np.nan
    with np.errstate(all="ignore"):
        import warnings
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            med = np.nanmedian(stack, axis=0)
    hole = np.isnan(med[..., 0])
    med = np.nan_to_num(med, nan=0.0)
    plate = np.clip(med + 0.5, 0, 255).astype(np.uint8)
    if hole.any():
        plate = cv2.inpaint(plate, hole.astype(np.uint8) * 255, 5, cv2.INPAINT_TELEA)
    return plate, float(hole.mean())
