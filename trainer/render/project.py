"""Projection of 3D Gaussians to screen-space splats (EWA), differentiable through autograd.

Follows the reference rules of docs/renderer.md: near plane 0.2, the 1.3 tan(fov/2) Jacobian
clamp, +0.3 low-pass, the 3-sigma radius of the larger eigenvalue, 16x16 tile rects.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from pdgs.camera import Camera
from pdgs.trainer.render.sh import eval_sh

TILE = 16
NEAR = 0.2


@dataclass
class Splats:
    """The visible Gaussians' screen-space parameters; index `ids` maps them to the input ids.

    ids:      [V] int64, input Gaussian id of each visible splat (increasing)
    mean2d:   [V, 2] pixel coordinates (u, v)
    conic:    [V, 3] (a, b, c) of the inverse 2D covariance
    opacity:  [V] after sigmoid
    color:    [V, 3] after SH, +0.5, clamp
    depth:    [V] view-space z
    radius:   [V] int64 pixels
    rect:     [V, 4] int64 tile rect (x0, y0, x1, y1), half-open
    """

    ids: torch.Tensor
    mean2d: torch.Tensor
    conic: torch.Tensor
    opacity: torch.Tensor
    color: torch.Tensor
    depth: torch.Tensor
    radius: torch.Tensor
    rect: torch.Tensor


def quat_to_rotmat(q: torch.Tensor) -> torch.Tensor:
    """q: [N, 4] (w, x, y, z), normalised here -> [N, 3, 3]."""
    q = q / q.norm(dim=-1, keepdim=True)
    w, x, y, z = q.unbind(-1)
    return torch.stack([
        1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
        2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
        2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y),
    ], dim=-1).reshape(-1, 3, 3)


def _finite_rows(*tensors: torch.Tensor) -> torch.Tensor:
    ok = None
    for t in tensors:
        f = torch.isfinite(t.flatten(1)).all(dim=1) if t.ndim > 1 else torch.isfinite(t)
        ok = f if ok is None else ok & f
    return ok


def project(means: torch.Tensor, log_scales: torch.Tensor, quats: torch.Tensor, opacity_raw: torch.Tensor,
            sh: torch.Tensor, camera: Camera, sh_degree: int) -> Splats:
    """means [N,3], log_scales [N,3], quats [N,4], opacity_raw [N], sh [N,K,3] -> visible Splats."""
    n = means.shape[0]
    assert means.shape == (n, 3) and log_scales.shape == (n, 3) and quats.shape == (n, 4)
    assert opacity_raw.shape == (n,) and sh.ndim == 3 and sh.shape[0] == n
    dev, dt = means.device, means.dtype
    w2c = torch.as_tensor(camera.world_to_camera, dtype=dt, device=dev)
    rot, trans = w2c[:3, :3], w2c[:3, 3]
    with torch.no_grad():
        p_view = means @ rot.T + trans
        ok = _finite_rows(means, log_scales, quats, opacity_raw, sh) & (p_view[:, 2] > NEAR)
        ok &= quats.norm(dim=-1) > 0
        ids = ok.nonzero().squeeze(1)
    means, log_scales, quats = means[ids], log_scales[ids], quats[ids]
    p = means @ rot.T + trans  # [V, 3]
    tz = p[:, 2]
    tan_x, tan_y = camera.tan_half_fov
    tx = torch.clamp(p[:, 0] / tz, -1.3 * tan_x, 1.3 * tan_x) * tz
    ty = torch.clamp(p[:, 1] / tz, -1.3 * tan_y, 1.3 * tan_y) * tz
    fx, fy = float(camera.fx), float(camera.fy)
    zeros = torch.zeros_like(tz)
    jac = torch.stack([fx / tz, zeros, -fx * tx / (tz * tz),
                       zeros, fy / tz, -fy * ty / (tz * tz)], dim=-1).reshape(-1, 2, 3)
    r = quat_to_rotmat(quats)
    m = r * torch.exp(log_scales)[:, None, :]  # R S
    cov3d = m @ m.transpose(1, 2)  # R S S R^T
    t = jac @ rot  # [V, 2, 3]
    cov2d = t @ cov3d @ t.transpose(1, 2)
    a = cov2d[:, 0, 0] + 0.3
    b = cov2d[:, 0, 1]
    c = cov2d[:, 1, 1] + 0.3
    det = a * c - b * b
    mean2d = torch.stack([fx * p[:, 0] / tz + float(camera.cx), fy * p[:, 1] / tz + float(camera.cy)], -1)
    with torch.no_grad():
        mid = 0.5 * (a + c)
        lam = mid + torch.sqrt(torch.clamp_min(mid * mid - det, 0.1))
        radius = torch.ceil(3.0 * torch.sqrt(lam))
        gx, gy = (camera.width + TILE - 1) // TILE, (camera.height + TILE - 1) // TILE
        u, v = mean2d[:, 0], mean2d[:, 1]
        x0 = torch.clamp(torch.floor((u - radius) / TILE), 0, gx)
        x1 = torch.clamp(torch.floor((u + radius + TILE - 1) / TILE), 0, gx)
        y0 = torch.clamp(torch.floor((v - radius) / TILE), 0, gy)
        y1 = torch.clamp(torch.floor((v + radius + TILE - 1) / TILE), 0, gy)
        keep = (det != 0) & ((x1 - x0) * (y1 - y0) > 0) & torch.isfinite(radius)
        sel = keep.nonzero().squeeze(1)
    inv = 1.0 / det[sel]
    conic = torch.stack([c[sel] * inv, -b[sel] * inv, a[sel] * inv], dim=-1)
    sel_ids = ids[sel]
    dirs = means[sel] - torch.as_tensor(camera.center, dtype=dt, device=dev)
    dirs = dirs / dirs.norm(dim=-1, keepdim=True)
    color = eval_sh(sh[sel_ids], dirs, sh_degree)
    opacity = torch.sigmoid(opacity_raw[sel_ids])
    rect = torch.stack([x0, y0, x1, y1], -1)[sel].long()
    return Splats(sel_ids, mean2d[sel], conic, opacity, color, p[sel, 2].detach(), radius[sel].long(), rect)
