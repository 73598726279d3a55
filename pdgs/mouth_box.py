"""The box around a frame's lips, one definition for the trainer's mouth-region loss
(loss.mouth_weight) and pdgs-eval's mouth PSNR: the bounding box of the lip landmarks widened by
`margin` x the mouth width (the landmarks' x extent) on each side, clipped to the image.
Torch-free: lips [L, 2] pixels (numpy, any float type) -> (x0, y0, x1, y1), end-exclusive."""

from __future__ import annotations

import math

import numpy as np

MOUTH_MARGIN = 0.25  # a quarter of the mouth width on each side


def mouth_box(lips, size: int, margin: float = MOUTH_MARGIN) -> tuple[int, int, int, int]:
    """(x0, y0, x1, y1) of the box around lips [L, 2] in a size x size image; empty (x1 <= x0 or
    y1 <= y0) when the lips lie off the image."""
    pts = np.asarray(lips)
    lo, hi = pts.min(0), pts.max(0)
    pad = margin * float(hi[0] - lo[0])
    x0, y0 = (min(max(math.floor(float(v) - pad), 0), size) for v in lo)
    x1, y1 = (min(max(math.ceil(float(v) + pad), 0), size) for v in hi)
    return x0, y0, x1, y1
