"""A plain numpy port of the reference splatting rules, for the GPU renderer's tests: projection
per Gaussian (float64 or float32), per-pixel compositing over the depth-sorted list."""

from __future__ import annotations

import numpy as np

SH_C0 = 0.28209479177387814
SH_C1 = 0.4886025119029199
SH_C2 = (1.0925484305920792, -1.0925484305920792, 0.31539156525252005, -1.0925484305920792,
         0.5462742152960396)
SH_C3 = (-0.5900435899266435, 2.890611442640554, -0.4570457994644658, 0.3731763325901154,
         -0.4570457994644658, 1.445305721320277, -0.5900435899266435)


def sh_colour(sh: np.ndarray, dirs: np.ndarray) -> np.ndarray:
    """sh [N, K, 3], dirs [N, 3] unit -> colour [N, 3] (SH + 0.5, clamped at 0)."""
    k = sh.shape[1]
    x, y, z = (dirs[:, i:i + 1] for i in range(3))
    c = SH_C0 * sh[:, 0]
    if k > 1:
        c = c - SH_C1 * y * sh[:, 1] + SH_C1 * z * sh[:, 2] - SH_C1 * x * sh[:, 3]
    if k > 4:
        xx, yy, zz, xy, yz, xz = x * x, y * y, z * z, x * y, y * z, x * z
        c = (c + SH_C2[0] * xy * sh[:, 4] + SH_C2[1] * yz * sh[:, 5]
             + SH_C2[2] * (2 * zz - xx - yy) * sh[:, 6]
             + SH_C2[3] * xz * sh[:, 7] + SH_C2[4] * (xx - yy) * sh[:, 8])
    if k > 9:
        c = (c + SH_C3[0] * y * (3 * xx - yy) * sh[:, 9] + SH_C3[1] * xy * z * sh[:, 10]
             + SH_C3[2] * y * (4 * zz - xx - yy) * sh[:, 11]
             + SH_C3[3] * z * (2 * zz - 3 * xx - 3 * yy) * sh[:, 12]
             + SH_C3[4] * x * (4 * zz - xx - yy) * sh[:, 13] + SH_C3[5] * z * (xx - yy) * sh[:, 14]
             + SH_C3[6] * x * (xx - 3 * yy) * sh[:, 15])
    return np.maximum(c + 0.5, 0.0)


def project(cloud, camera, dtype=np.float64) -> dict:
    """Projected Gaussians: xy [N,2], depth [N], conic [N,3], opacity [N], colour [N,3],
    rect [N,4] (tile x0, y0, x1, y1), visible [N] bool."""
    f = dtype
    means = cloud.means.astype(f)
    r_w = camera.rotation.astype(f)
    t = means @ r_w.T + camera.translation.astype(f)
    with np.errstate(all="ignore"):
        opacity = 1 / (1 + np.exp(-cloud.opacity_raw.astype(f)))
        q = cloud.quats.astype(f)
        q = q / np.linalg.norm(q, axis=1, keepdims=True)
        w, x, y, z = q.T
        rot = np.stack([
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ], 1)  # [N, 3, 3]
        m = rot * np.exp(cloud.log_scales.astype(f))[:, None, :]
        sigma = m @ np.transpose(m, (0, 2, 1))
        tx, ty = camera.tan_half_fov
        lim = np.array([1.3 * tx, 1.3 * ty], f)
        tz = t[:, 2]
        txy = np.clip(t[:, :2] / tz[:, None], -lim, lim) * tz[:, None]
        fx, fy = f(camera.fx), f(camera.fy)
        zero = np.zeros_like(tz)
        j = np.stack([np.stack([fx / tz, zero, -(fx * txy[:, 0]) / (tz * tz)], -1),
                      np.stack([zero, fy / tz, -(fy * txy[:, 1]) / (tz * tz)], -1)], 1)  # [N, 2, 3]
        tm = j @ r_w
        cov = tm @ sigma @ np.transpose(tm, (0, 2, 1))
        a = cov[:, 0, 0] + f(0.3)
        b = cov[:, 0, 1]
        c = cov[:, 1, 1] + f(0.3)
        det = a * c - b * b
        conic = np.stack([c, -b, a], -1) / det[:, None]
        mid = f(0.5) * (a + c)
        root = np.sqrt(np.maximum(f(0.1), mid * mid - det))
        radius = np.ceil(3 * np.sqrt(np.maximum(mid + root, mid - root)))
        xy = np.stack([fx * t[:, 0] / tz + f(camera.cx), fy * t[:, 1] / tz + f(camera.cy)], -1)
        grid = np.array([-(-camera.width // 16), -(-camera.height // 16)])
        lo = np.clip(np.floor((xy - radius[:, None]) / 16), 0, grid)
        hi = np.clip(np.floor((xy + radius[:, None] + 15) / 16), 0, grid)
        rect = np.concatenate([lo, hi], 1)
        dirs = means - camera.center.astype(f)
        dirs = dirs / np.linalg.norm(dirs, axis=1, keepdims=True)
        colour = sh_colour(cloud.sh.astype(f), dirs)
        finite = np.all(np.isfinite(np.concatenate(
            [means, cloud.log_scales, cloud.quats, cloud.opacity_raw[:, None], xy, conic, radius[:, None],
             colour, cloud.sh.reshape(len(cloud), -1)], 1)), axis=1)
        visible = (finite & (tz > 0.2) & (det != 0) & (rect[:, 2] > rect[:, 0]) & (rect[:, 3] > rect[:, 1]))
    rect = np.where(visible[:, None], np.nan_to_num(rect), 0).astype(np.int64)
    return {"xy": xy, "depth": tz, "conic": conic, "opacity": opacity, "colour": colour, "rect": rect,
            "visible": visible}


def composite_pixel(p: dict, order: np.ndarray, px: float, py: float, background, dtype=np.float64):
    """The reference pixel loop over Gaussians `order` (depth-sorted ids): (rgb [3], T)."""
    f = dtype
    xy, conic, o, col = p["xy"][order], p["conic"][order], p["opacity"][order], p["colour"][order]
    dx = xy[:, 0] - f(px)
    dy = xy[:, 1] - f(py)
    power = f(-0.5) * (conic[:, 0] * dx * dx + conic[:, 2] * dy * dy) - conic[:, 1] * dx * dy
    alpha = np.minimum(f(0.99), o * np.exp(power))
    use = (power <= 0) & (alpha >= f(1.0 / 255.0))
    alpha = np.where(use, alpha, f(0.0))
    t_after = np.cumprod(f(1.0) - alpha)
    stop = np.nonzero(use & (t_after < f(1e-4)))[0]
    k = stop[0] if stop.size else len(order)
    alpha, col = alpha[:k], col[:k]
    t_before = np.concatenate([[f(1.0)], np.cumprod(f(1.0) - alpha)])
    rgb = (col * (alpha * t_before[:-1])[:, None]).sum(0)
    t_final = t_before[-1]
    return rgb + t_final * np.asarray(background, f), t_final


def render(cloud, camera, dtype=np.float64) -> tuple[np.ndarray, np.ndarray]:
    """The whole image [H, W, 3] and alpha [H, W] (slow: for small test scenes only)."""
    p = project(cloud, camera, dtype)
    vis = np.nonzero(p["visible"])[0]
    order = vis[np.lexsort((vis, p["depth"][vis]))]  # by depth, ties by index
    img = np.zeros((camera.height, camera.width, 3))
    alpha = np.zeros((camera.height, camera.width))
    rect = p["rect"][order]
    for ty in range(-(-camera.height // 16)):
        for tx in range(-(-camera.width // 16)):
            here = order[(rect[:, 0] <= tx) & (tx < rect[:, 2]) & (rect[:, 1] <= ty) & (ty < rect[:, 3])]
            for y in range(ty * 16, min(ty * 16 + 16, camera.height)):
                for x in range(tx * 16, min(tx * 16 + 16, camera.width)):
                    rgb, t = composite_pixel(p, here, x, y, camera.background, dtype)
                    img[y, x] = rgb
                    alpha[y, x] = 1 - t
    return img, alpha


def test_reference_one_gaussian_matches_closed_form():
    """The numpy port itself, on an axis-aligned Gaussian whose 2D covariance is diagonal."""
    from pdgs.camera import Camera
    from pdgs.gaussians import GaussianCloud, rgb_to_sh_dc

    cam = Camera(32, 32, 40.0, 40.0, 16.0, 16.0, np.eye(4), (0.0, 0.0, 0.0))
    cloud = GaussianCloud(np.array([[0.0, 0.0, 2.0]]), np.log([[0.1, 0.05, 0.01]]),
                          np.array([[1.0, 0, 0, 0]]),
                          np.array([2.0]), rgb_to_sh_dc(np.array([[1.0, 0.5, 0.25]]))[:, None, :])
    p = project(cloud, cam)
    va = (40 * 0.1 / 2) ** 2 + 0.3
    vc = (40 * 0.05 / 2) ** 2 + 0.3
    np.testing.assert_allclose(p["conic"][0], [1 / va, 0.0, 1 / vc], rtol=1e-6, atol=1e-12)
    rgb, _ = composite_pixel(p, np.array([0]), 17.0, 16.0, (0, 0, 0))
    alpha = min(0.99, 1 / (1 + np.exp(-2.0)) * np.exp(-0.5 / va))
    np.testing.assert_allclose(rgb, alpha * np.array([1.0, 0.5, 0.25]), rtol=1e-5)
