"""Per-frame masks (person from selfie segmentation, face hull and mouth interior from landmarks) and
the static background plate (median over sampled frames where the person is absent, rest inpainted)."""

from __future__ import annotations

import cv2
import numpy as np

from pdgs.trainer.prepare.topology import INNER_LIP_RING, N_MESH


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
    covered in every sample are filled by cv2.inpaint (Telea) at a quarter of the size."""
    n = len(frames)
    s = frames[0].shape[0]
    kernel = np.ones((9, 9), np.uint8)
    off = np.stack([cv2.dilate(p, kernel) < 64 for p in person])  # [N, S, S] bool
    # np.nanmedian is slow: mark covered samples 65535 so a (radix) sort puts them last, and the
    # lower median of the k valid samples is at index (k - 1) // 2
    stack = np.where(off[..., None], np.stack(frames).astype(np.uint16), np.uint16(65535))
    per_pixel = np.ascontiguousarray(stack.reshape(n, -1).T)  # [S*S*3, N]
    per_pixel.sort(axis=1, kind="stable")
    k = np.repeat(off.reshape(n, -1).sum(0), 3)  # [S*S*3]
    med = per_pixel[np.arange(per_pixel.shape[0]), (np.maximum(k, 1) - 1) // 2]
    hole = (k == 0).reshape(s, s, 3)[..., 0]
    plate = np.where(k > 0, med, 0).astype(np.uint8).reshape(s, s, 3)
    if hole.any():
        # inpainting costs grow with the hole; the filled area is smooth anyway, so fill at a
        # quarter of the size and paste the upscaled result into the hole only
        s = plate.shape[0]
        small = cv2.resize(plate, (max(16, s // 4),) * 2, interpolation=cv2.INTER_AREA)
        # a small pixel is known only when none of its area is hole: one that averaged the hole's
        # zeros in is darker than the background, and inpainting spread it along the hole's edge as
        # a dotted dark outline that showed wherever the avatar's own outline is not opaque
        small_hole = (cv2.resize(hole.astype(np.float32), small.shape[:2][::-1],
                                 interpolation=cv2.INTER_AREA) > 0).astype(np.uint8) * 255
        filled = cv2.inpaint(small, small_hole, 3, cv2.INPAINT_TELEA)
        up = cv2.resize(filled, (s, s), interpolation=cv2.INTER_LINEAR)
        plate[hole] = up[hole]
    return plate, float(hole.mean())
