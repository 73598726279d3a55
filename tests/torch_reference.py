"""The reference image for the player's tests: the trainer's torch renderer, in float64."""

from __future__ import annotations

import numpy as np
import torch

from pdgs.trainer.render import cloud_tensors, render


def reference_render(cloud, camera, dtype=torch.float64) -> tuple[np.ndarray, np.ndarray]:
    """-> (image [H, W, 3], alpha [H, W]) as numpy float64."""
    with torch.no_grad():
        out = render(**cloud_tensors(cloud, dtype=dtype), camera=camera)
    return out.image.numpy(), out.alpha.numpy()
