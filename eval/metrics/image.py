"""Full-reference image fidelity: PSNR (optionally masked), SSIM (Wang et al. 2004), and the face
crop box both are also reported on, since what is composited moves full-frame PSNR by several dB."""

from __future__ import annotations

import math

import cv2
import numpy as np

# Wang et al. 2004: 11x11 Gaussian window, sigma 1.5, K1 = 0.01, K2 = 0.03, dynamic range L = 1
SSIM_WINDOW = 11
SSIM_SIGMA = 1.5
SSIM_K1 = 0.01
SSIM_K2 = 0.03


def to_float01(img: np.ndarray) -> np.ndarray:
    """[H, W, C] uint8 (0-255) or float (already in [0, 1]) -> float64 in [0, 1]."""
    img = np.asarray(img)
    if img.dtype == np.uint8:
        return img.astype(np.float64) / 255.0
    if not np.issubdtype(img.dtype, np.floating):
        raise TypeError(f"images must be uint8 or float in [0, 1], got {img.dtype}")
    return img.astype(np.float64)


def _check_pair(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    a, b = to_float01(a), to_float01(b)
    if a.shape != b.shape:
        raise ValueError(f"image shapes differ: {a.shape} vs {b.shape}")
    if a.ndim == 2:
        a, b = a[..., None], b[..., None]
    if a.ndim != 3:
        raise ValueError(f"images must be [H, W, C] or [H, W], got {a.shape}")
    return a, b


def squared_error(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """[H, W] float64: the squared difference of two images [H, W, C] (uint8, or float in [0, 1]) in
    [0, 1] units, the mean over channels."""
    a, b = _check_pair(a, b)
    return np.square(a - b).mean(axis=2)


def psnr(a: np.ndarray, b: np.ndarray, mask: np.ndarray | None = None) -> float:
    """PSNR in dB of two images [H, W, 3] (uint8, or float in [0, 1]): 10 log10(1 / MSE) with the MSE
    over all channels of the pixels in `mask` ([H, W] bool, or float weights in [0, 1]; None: all).
    Identical images give inf."""
    se = squared_error(a, b)
    if mask is None:
        mse = float(se.mean())
    else:
        w = np.asarray(mask, np.float64)
        if w.shape != se.shape:
            raise ValueError(f"mask shape {w.shape} is not the images' [H, W] {se.shape}")
        if w.sum() <= 0:
            raise ValueError("mask is empty")
        mse = float((se * w).sum() / w.sum())
    return math.inf if mse == 0.0 else 10.0 * math.log10(1.0 / mse)


def ssim(a: np.ndarray, b: np.ndarray) -> float:
    """Mean SSIM of two images [H, W, C] (uint8, or float in [0, 1]): Wang et al.'s index with an 11x11
    Gaussian window (sigma 1.5), C1 = (0.01)^2, C2 = (0.03)^2 for range 1, averaged over the 'valid'
    window positions (no padding, as in the reference MATLAB code) and then over channels."""
    a, b = _check_pair(a, b)
    h, w = a.shape[:2]
    if min(h, w) < SSIM_WINDOW:
        raise ValueError(f"images must be at least {SSIM_WINDOW}x{SSIM_WINDOW} for SSIM, got {h}x{w}")
    c1, c2 = SSIM_K1**2, SSIM_K2**2
    r = SSIM_WINDOW // 2

    def blur(x):  # Gaussian-weighted local mean; the border rows are cropped below ("valid")
        return cv2.GaussianBlur(x, (SSIM_WINDOW, SSIM_WINDOW), SSIM_SIGMA,
                                borderType=cv2.BORDER_REPLICATE)[r:h - r, r:w - r]

    vals = []
    for c in range(a.shape[2]):
        x, y = np.ascontiguousarray(a[..., c]), np.ascontiguousarray(b[..., c])
        mx, my = blur(x), blur(y)
        sxx = blur(x * x) - mx * mx
        syy = blur(y * y) - my * my
        sxy = blur(x * y) - mx * my
        m = ((2 * mx * my + c1) * (2 * sxy + c2)) / ((mx * mx + my * my + c1) * (sxx + syy + c2))
        vals.append(float(m.mean()))
    return float(np.mean(vals))


def face_crop_box(landmarks_2d: np.ndarray, size: tuple[int, int], margin: float = 0.15
                  ) -> tuple[int, int, int, int]:
    """Square crop (x0, y0, x1, y1), end-exclusive, around 2D landmarks [N, 2] or [T, N, 2] in pixels
    (a sequence gives one box for all frames: the union of its landmarks, so every frame's crop is
    the same region). The landmarks' bounding box is made square on its longer side, grown by
    `margin` times that side on each side, and clipped to the image `size` = (H, W)."""
    pts = np.asarray(landmarks_2d, np.float64).reshape(-1, 2)
    pts = pts[np.isfinite(pts).all(axis=1)]
    if len(pts) == 0:
        raise ValueError("no finite landmarks for the face crop")
    h, w = int(size[0]), int(size[1])
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    cx, cy = (lo + hi) / 2
    half = max(hi - lo) / 2 * (1 + 2 * margin)
    x0, y0 = max(0, math.floor(cx - half)), max(0, math.floor(cy - half))
    x1, y1 = min(w, math.ceil(cx + half) + 1), min(h, math.ceil(cy + half) + 1)
    if x1 <= x0 or y1 <= y0:
        raise ValueError(f"face crop box ({x0}, {y0}, {x1}, {y1}) lies outside the {w}x{h} image")
    return x0, y0, x1, y1


def crop(img: np.ndarray, box: tuple[int, int, int, int]) -> np.ndarray:
    """img[y0:y1, x0:x1] for a box from `face_crop_box`."""
    x0, y0, x1, y1 = box
    return img[y0:y1, x0:x1]
