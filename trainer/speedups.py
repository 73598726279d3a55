"""The pieces of SpeedConfig that the training step uses: the Stage 2 face region (the sub-tiles
around the projected face mesh) and the crop of the image terms to it.

The image terms on a crop are scaled by the crop's share of the frame, so that every pixel inside
it pulls with the same weight as in the full-frame mean (the balance against the motion losses
is kept); pixels outside the region are neither rendered nor scored.
"""

from __future__ import annotations

import torch

from pdgs.trainer.data import TrainingData
from pdgs.trainer.losses import project_points
from pdgs.trainer.render.tiles import SUB, region_around


def face_region(data: TrainingData, t: int, deform: torch.Tensor, margin: float) -> tuple[int, int, int, int] | None:
    """Sub-tile rect (sx0, sy0, sx1, sy1), half-open, around frame t's face mesh (neutral +
    deform [V, 3], posed with the frame's head pose) plus `margin` x the frame size on each side;
    None (the whole frame) when the face is out of view."""
    cam = data.camera
    with torch.no_grad():
        uv = project_points(data.neutral + deform, data.poses[t], cam.fx, cam.fy, cam.cx, cam.cy)
    if not bool(torch.isfinite(uv).all()):
        return None
    region = region_around(uv, margin * data.res, data.res, data.res)
    return region if region[2] > region[0] and region[3] > region[1] else None


def crop_to_region(images: list[torch.Tensor], region: tuple[int, int, int, int], size: int):
    """images [R, R, ...] -> (the same cropped to the region's pixels, the crop's share of R x R)."""
    sx0, sy0, sx1, sy1 = region
    x0, y0, x1, y1 = sx0 * SUB, sy0 * SUB, min(sx1 * SUB, size), min(sy1 * SUB, size)
    share = (x1 - x0) * (y1 - y0) / float(size * size)
    return [im[y0:y1, x0:x1] for im in images], share
