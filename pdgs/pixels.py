"""Float images to 8-bit: the one rounding rule of every PNG, video frame and metric input."""

from __future__ import annotations

import numpy as np


def to_rgb8(image: np.ndarray) -> np.ndarray:
    """[H, W, C] float in [0, 1] -> uint8, rounded to nearest and clipped; uint8 passes through."""
    image = np.asarray(image)
    if image.dtype == np.uint8:
        return image
    return np.clip(np.rint(image * 255.0), 0, 255).astype(np.uint8)


def resize_square(img: np.ndarray, size: int) -> np.ndarray:
    """A square image [S, S, ...] at size x size (area filter); itself when already that size."""
    if img.shape[0] == size:
        return img
    import cv2

    return cv2.resize(img, (size, size), interpolation=cv2.INTER_AREA)
