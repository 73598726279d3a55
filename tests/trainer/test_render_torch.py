"""The torch renderer against the reference rules: known answers, a naive per-pixel loop, and
gradients against finite differences."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from pdgs.camera import Camera, look_at
from pdgs.gaussians import GaussianCloud, rgb_to_sh_dc
from pdgs.scenes import random_cloud
from pdgs.trainer.render import cloud_tensors, render, render_cloud
from pdgs.trainer.render.project import project


def _camera(w=32, h=24, fx=30.0, fy=36.0, cx=None, cy=None, bg=(0.1, 0.2, 0.3), w2c=None):
    return Camera(w, h, fx, fy, w / 2 if cx is None else cx, h / 2 if cy is None else cy,
                  np.eye(4) if w2c is None else w2c, bg)


def _one(mean, scale, opacity_raw, rgb, quat=(1.0, 0.0, 0.0, 0.0)) -> GaussianCloud:
    return GaussianCloud(np.array([mean]), np.log(np.array([scale])), np.array([quat]),
                         np.array([opacity_raw]), rgb_to_sh_dc(np.array([rgb]))[:, None, :])


def naive_render(cloud: GaussianCloud, cam: Camera) -> np.ndarray:
    """The reference pixel loop, literally: every pixel of every tile in a splat's rect."""
    s = project(**cloud_tensors(cloud, dtype=torch.float64), camera=cam, sh_degree=cloud.sh_degree)
    img = np.zeros((cam.height, cam.width, 3))
    order = np.argsort(s.depth.numpy(), kind="stable")
    mean, con = s.mean2d.detach().numpy(), s.conic.detach().numpy()
    op, col, rect = s.opacity.detach().numpy(), s.color.detach().numpy(), s.rect.numpy()
    for y in range(cam.height):
        for x in range(cam.width):
            tx, ty = x // 16, y // 16
            c, t = np.zeros(3), 1.0
            for i in order:
                if not (rect[i, 0] <= tx < rect[i, 2] and rect[i, 1] <= ty < rect[i, 3]):
                    continue
                dx, dy = x - mean[i, 0], y - mean[i, 1]
                power = -0.5 * (con[i, 0] * dx * dx + con[i, 2] * dy * dy) - con[i, 1] * dx * dy
                if power > 0:
                    continue
                alpha = min(0.99, op[i] * math.exp(power))
                if alpha < 1 / 255:
                    continue
                if t * (1 - alpha) < 1e-4:
                    break
                c += col[i] * alpha * t
                t *= 1 - alpha
            img[y, x] = c + t * np.array(cam.background)
    return img


def test_zero_opacity_renders_background():
    cloud = random_cloud(200, seed=1, opacity_range=(-60.0, -50.0))
    cam = _camera()
    img = render_cloud(cloud, cam)
    assert np.allclose(img, np.array(cam.background, np.float32)[None, None], atol=0)


def test_empty_and_nonfinite_gaussians_are_culled():
    cam = _camera()
    cloud = random_cloud(50, seed=2)
    ref = render_cloud(cloud, cam)
    bad = random_cloud(3, seed=3)
    bad.means[0, 0] = np.nan
    bad.log_scales[1, 2] = np.inf
    bad.quats[2] = 0.0
    img = render_cloud(GaussianCloud.concat([cloud, bad]), cam)
    assert np.isfinite(img).all()
    np.testing.assert_allclose(img, ref, atol=1e-6)
    empty = render_cloud(cloud.subset(np.zeros(0, int)), cam)
    assert np.allclose(empty, np.array(cam.background, np.float32))


def test_one_gaussian_is_the_hand_computed_ellipse():
    # Axis-aligned Gaussian on the optical axis: sigma_x = fx s_x / z, sigma_y = fy s_y / z, plus
    # the 0.3 px^2 low-pass; the principal point is off-centre and the pixels non-square.
    cam = _camera(w=48, h=40, fx=40.0, fy=50.0, cx=20.3, cy=18.6, bg=(0.0, 0.0, 0.0))
    z, sx, sy = 4.0, 0.3, 0.2
    cloud = _one([0.0, 0.0, z], [sx, sy, 0.1], 2.0, [0.8, 0.4, 0.2])
    img = render_cloud(cloud, cam)
    u0, v0 = 20.3, 18.6
    var_x, var_y = (40.0 * sx / z) ** 2 + 0.3, (50.0 * sy / z) ** 2 + 0.3
    o = 1 / (1 + math.exp(-2.0))
    ys, xs = np.mgrid[0:40, 0:48]
    alpha = np.minimum(0.99, o * np.exp(-0.5 * ((xs - u0) ** 2 / var_x + (ys - v0) ** 2 / var_y)))
    radius = math.ceil(3 * math.sqrt(max(var_x, var_y)))
    tx = (math.floor((u0 - radius) / 16), math.floor((u0 + radius + 15) / 16))
    ty = (math.floor((v0 - radius) / 16), math.floor((v0 + radius + 15) / 16))
    in_rect = (xs // 16 >= tx[0]) & (xs // 16 < tx[1]) & (ys // 16 >= ty[0]) & (ys // 16 < ty[1])
    alpha = np.where((alpha >= 1 / 255) & in_rect, alpha, 0.0)
    expected = alpha[..., None] * np.array([0.8, 0.4, 0.2])
    np.testing.assert_allclose(img, expected, atol=2e-6)
    assert (img[alpha == 0] == 0).all() and (img[alpha > 0].max(axis=-1) > 0).all()


@pytest.mark.parametrize("seed,degree", [(0, 0), (1, 1), (2, 3)])
def test_matches_naive_pixel_loop(seed, degree):
    rng = np.random.default_rng(seed)
    w2c = look_at(rng.normal(0, 0.3, 3) + [0, 0, -0.5], [0, 0, 3.0], up=(0.2, -1, 0))
    cam = _camera(w=37, h=29, fx=33.0, fy=27.0, cx=15.3, cy=16.1, w2c=w2c)
    cloud = random_cloud(60, sh_degree=degree, seed=seed, opacity_range=(-1, 6))
    img = render_cloud(cloud, cam)
    np.testing.assert_allclose(img, naive_render(cloud, cam), atol=2e-5)


def test_small_chunks_give_the_same_image():
    cloud = random_cloud(300, sh_degree=1, seed=5)
    cam = _camera(w=64, h=48, fx=50, fy=50)
    t = cloud_tensors(cloud)
    with torch.no_grad():
        a = render(**t, camera=cam).image
        b = render(**t, camera=cam, chunk_budget=64).image
    torch.testing.assert_close(a, b, atol=1e-6, rtol=0)


def _fd_scene():
    rng = np.random.default_rng(7)
    n = 6
    cloud = GaussianCloud(
        means=np.c_[rng.uniform(-0.5, 0.5, (n, 2)), rng.uniform(2.5, 3.5, n)],
        log_scales=np.log(rng.uniform(0.15, 0.4, (n, 3))), quats=rng.normal(size=(n, 4)),
        opacity_raw=rng.uniform(-1, 1.5, n), sh=rng.normal(0, 0.4, (n, 16, 3)),
    )
    return cloud, _camera(w=24, h=20, fx=22.0, fy=20.0, cx=11.7, cy=9.2)


@pytest.mark.parametrize("name", ["means", "log_scales", "quats", "opacity_raw", "sh"])
def test_gradients_match_finite_differences(name):
    cloud, cam = _fd_scene()
    params = cloud_tensors(cloud, dtype=torch.float64)
    weights = torch.from_numpy(np.random.default_rng(0).normal(size=(cam.height, cam.width, 3)))
    bg = torch.tensor(cam.background, dtype=torch.float64)

    def loss(p):
        out = render(**p, camera=cam, background=bg)
        return (out.image * weights).sum() + 0.7 * out.alpha.sum()

    params[name].requires_grad_(True)
    loss(params).backward()
    analytic = params[name].grad.clone()
    rng = np.random.default_rng(1)
    eps = 1e-6
    for _ in range(4):
        direction = torch.from_numpy(rng.normal(size=tuple(params[name].shape)))
        with torch.no_grad():
            plus = dict(params, **{name: params[name] + eps * direction})
            minus = dict(params, **{name: params[name] - eps * direction})
            numeric = (loss(plus) - loss(minus)) / (2 * eps)
        predicted = (analytic * direction).sum()
        tolerance = 1e-5 * max(1.0, abs(float(numeric)))
        assert abs(float(predicted - numeric)) <= tolerance, (name, predicted, numeric)


def test_densification_statistics():
    cloud = random_cloud(100, seed=4)
    cloud.means[0] = [0, 0, -5]  # behind the camera
    cam = _camera(w=64, h=48, fx=50, fy=50)
    p = {k: v.requires_grad_() for k, v in cloud_tensors(cloud).items()}
    out = render(**p, camera=cam)
    out.image.sum().backward()
    assert out.radii.shape == (100,) and out.radii[0] == 0 and not out.visible[0]
    assert (out.radii[out.visible] > 0).all()
    g = out.means2d.grad
    assert g.shape == (100, 2) and (g[0] == 0).all()
    assert (g[out.visible].abs().sum(-1) > 0).float().mean() > 0.5


@pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA device")
def test_cuda_matches_cpu():
    cloud = random_cloud(500, sh_degree=2, seed=9)
    cam = _camera(w=64, h=48, fx=50, fy=50)
    np.testing.assert_allclose(render_cloud(cloud, cam, device="cuda"), render_cloud(cloud, cam), atol=1e-5)


def test_compiled_kernels_match_eager():
    from pdgs.trainer.render import rasterize

    cloud = random_cloud(150, sh_degree=1, seed=11)
    cam = _camera(w=40, h=32, fx=40, fy=40)
    p = {k: v.requires_grad_() for k, v in cloud_tensors(cloud).items()}
    results = []
    try:
        for compiled in (False, True):
            rasterize.use_compiled_kernels(compiled)
            out = render(**p, camera=cam)
            grads = torch.autograd.grad(out.image.square().sum(), list(p.values()))
            results.append((out.image.detach(), grads))
    finally:
        rasterize.use_compiled_kernels(False)
    (img_a, grads_a), (img_b, grads_b) = results
    torch.testing.assert_close(img_a, img_b, atol=1e-5, rtol=1e-5)
    for a, b in zip(grads_a, grads_b, strict=True):
        torch.testing.assert_close(a, b, atol=1e-4, rtol=1e-4)


def test_shape_buckets_change_no_pixel_and_no_gradient():
    from pdgs.trainer.render.tiles import intersect, plan_chunks

    cloud = random_cloud(300, sh_degree=1, seed=5)
    cam = _camera(w=64, h=48, fx=50, fy=50)
    results = []
    for buckets in (False, True):
        p = {k: v.requires_grad_() for k, v in cloud_tensors(cloud).items()}
        out = render(**p, camera=cam, chunk_budget=4096, shape_buckets=buckets)
        grads = torch.autograd.grad(out.image.square().sum() + out.alpha.sum(), list(p.values()))
        results.append((out.image.detach(), out.alpha.detach(), grads))
    (img_a, alpha_a, grads_a), (img_b, alpha_b, grads_b) = results
    torch.testing.assert_close(img_a, img_b, atol=1e-6, rtol=0)
    torch.testing.assert_close(alpha_a, alpha_b, atol=1e-6, rtol=0)
    for a, b in zip(grads_a, grads_b, strict=True):
        torch.testing.assert_close(a, b, atol=1e-4, rtol=1e-4)  # summation order only
    # the shapes that make torch.compile recompile (1 sub-tile, lists of 1 or 2) never occur
    with torch.no_grad():
        s = project(**cloud_tensors(cloud), camera=cam, sh_degree=1)
        pairs = intersect(s.mean2d, s.conic, s.opacity, s.depth, s.rect, 64, 48)
        plain = plan_chunks(*pairs, 64, 48, budget=4096)
        padded = plan_chunks(*pairs, 64, 48, budget=4096, min_batch=2, min_length=8)
    assert min(c.splat.shape[0] for c in plain) == 1  # the budget forces single sub-tiles here
    assert min(c.splat.shape[0] for c in padded) >= 2 and min(c.splat.shape[1] for c in padded) >= 8
    assert sum(int(c.valid.sum()) for c in padded) == sum(int(c.valid.sum()) for c in plain) == pairs[0].shape[0]


def test_region_renders_only_its_sub_tiles_and_the_same_pixels_there():
    from pdgs.trainer.render.tiles import region_around

    cloud = random_cloud(300, sh_degree=1, seed=6)
    cam = _camera(w=64, h=48, fx=50, fy=50)
    t = cloud_tensors(cloud)
    region = region_around(torch.tensor([[20.0, 10.0], [30.0, 25.0]]), 3.0, 64, 48)
    assert region == (2, 0, 5, 4)  # pixels 17..33 x 7..28 -> sub-tiles x 2..4, y 0..3
    with torch.no_grad():
        full = render(**t, camera=cam)
        part = render(**t, camera=cam, region=region)
    y0, y1, x0, x1 = 0, 32, 16, 40
    torch.testing.assert_close(part.image[y0:y1, x0:x1], full.image[y0:y1, x0:x1], atol=1e-6, rtol=0)
    outside = torch.ones(48, 64, dtype=torch.bool)
    outside[y0:y1, x0:x1] = False
    assert (part.alpha[outside] == 0).all() and (full.alpha[outside] > 0.01).any()
    bg = torch.tensor(cam.background, dtype=torch.float32)
    assert torch.equal(part.image[outside], bg.expand(int(outside.sum()), 3))


def test_compiled_intersection_gives_the_same_pairs():
    from pdgs.trainer.render import tiles

    cloud = random_cloud(200, sh_degree=0, seed=12)
    cam = _camera(w=48, h=40, fx=45, fy=45)
    with torch.no_grad():
        s = project(**cloud_tensors(cloud), camera=cam, sh_degree=0)
    results = []
    try:
        for compiled in (False, True):
            tiles.use_compiled_keep(compiled)
            results.append(tiles.intersect(s.mean2d, s.conic, s.opacity, s.depth, s.rect, 48, 40, (1, 0, 5, 4)))
    finally:
        tiles.use_compiled_keep(False)
    (splat_a, sub_a), (splat_b, sub_b) = results
    assert splat_a.shape[0] > 100
    assert torch.equal(splat_a, splat_b) and torch.equal(sub_a, sub_b)
    sx, sy = sub_a % 6, sub_a // 6
    assert ((sx >= 1) & (sx < 5) & (sy < 4)).all()  # inside the region
