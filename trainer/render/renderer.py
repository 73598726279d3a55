"""The trainer's differentiable Gaussian splatting renderer, the reference for the WGSL player."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from pdgs.camera import Camera
from pdgs.gaussians import GaussianCloud
from pdgs.trainer.render.project import project
from pdgs.trainer.render.rasterize import RasterizeFunction
from pdgs.trainer.render.tiles import intersect, plan_chunks


@dataclass
class RenderOutput:
    """image [H, W, 3]; alpha [H, W] = 1 - T; radii [N] int64 (0 = culled); visible [N] bool;
    means2d [N, 2]: after backward, means2d.grad is dL/d(screen mean) (zero where culled), the
    statistic adaptive densification uses."""

    image: torch.Tensor
    alpha: torch.Tensor
    radii: torch.Tensor
    visible: torch.Tensor
    means2d: torch.Tensor


def render(means: torch.Tensor, log_scales: torch.Tensor, quats: torch.Tensor, opacity_raw: torch.Tensor,
           sh: torch.Tensor, camera: Camera, background: torch.Tensor | None = None,
           sh_degree: int | None = None, chunk_budget: int = 1 << 18,
           region: tuple[int, int, int, int] | None = None, shape_buckets: bool = False) -> RenderOutput:
    """Render N Gaussians (means [N,3], log_scales [N,3], quats [N,4] wxyz, opacity_raw [N],
    sh [N,K,3]) with `camera`. background: [3] tensor, default camera.background.

    region: (sx0, sy0, sx1, sy1) half-open, in 8 x 8 sub-tiles: only its pixels are rendered, the
    rest is background with alpha 0 (and no gradient). shape_buckets: chunks of at least 2
    sub-tiles and lists of at least 8 entries (tiles.plan_chunks), so that torch.compile'd kernels
    do not recompile when the Gaussian count changes; the image is the same."""
    n = means.shape[0]
    if sh_degree is None:
        sh_degree = int(round(sh.shape[1] ** 0.5)) - 1
    dev, dt = means.device, means.dtype
    if background is None:
        background = torch.tensor(camera.background, dtype=dt, device=dev)
    w, h = camera.width, camera.height
    s = project(means, log_scales, quats, opacity_raw, sh, camera, sh_degree)
    means2d = torch.zeros((n, 2), dtype=dt, device=dev, requires_grad=torch.is_grad_enabled())
    mean2d = s.mean2d + means2d[s.ids]
    with torch.no_grad():
        pair_splat, pair_subtile = intersect(s.mean2d, s.conic, s.opacity, s.depth, s.rect, w, h, region)
        buckets = {"min_batch": 2, "min_length": 8} if shape_buckets else {}
        chunks = plan_chunks(pair_splat, pair_subtile, w, h, chunk_budget, **buckets)
    rgb, trans = RasterizeFunction.apply(mean2d, s.conic, s.opacity, s.color, chunks, w * h)
    image = (rgb + trans[:, None] * background).reshape(h, w, 3)
    radii = torch.zeros(n, dtype=torch.int64, device=dev)
    radii[s.ids] = s.radius
    visible = radii > 0
    return RenderOutput(image, (1.0 - trans).reshape(h, w), radii, visible, means2d)


def cloud_tensors(cloud: GaussianCloud, device=None, dtype=torch.float32) -> dict[str, torch.Tensor]:
    """The cloud's raw parameters as tensors, keyed by render()'s argument names."""
    def t(a):
        return torch.as_tensor(np.asarray(a), dtype=dtype, device=device)
    return {"means": t(cloud.means), "log_scales": t(cloud.log_scales), "quats": t(cloud.quats),
            "opacity_raw": t(cloud.opacity_raw), "sh": t(cloud.sh)}


def render_cloud(cloud: GaussianCloud, camera: Camera, device=None) -> np.ndarray:
    """Render a numpy cloud without gradients -> image [H, W, 3] float32."""
    with torch.no_grad():
        out = render(**cloud_tensors(cloud, device), camera=camera)
    return out.image.cpu().numpy().astype(np.float32)
