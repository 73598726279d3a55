"""The WGSL renderer against known answers and the torch reference renderer."""

from __future__ import annotations

import numpy as np
import pytest

from pdgs.camera import Camera, look_at
from pdgs.gaussians import GaussianCloud, rgb_to_sh_dc
from pdgs.player.gpu.context import adapter_available
from pdgs.scenes import head_camera, random_cloud, synthetic_head

from torch_reference import reference_render

pytestmark = pytest.mark.skipif(not adapter_available(),
                                reason="no wgpu adapter (install mesa-vulkan-drivers)")


@pytest.fixture(scope="module")
def renderer():
    from pdgs.player.gpu.renderer import GpuRenderer

    return GpuRenderer()


def _one(mean, scale, opacity_raw, rgb) -> GaussianCloud:
    return GaussianCloud(np.array([mean]), np.log(np.array([scale])), np.array([[1.0, 0.0, 0.0, 0.0]]),
                         np.array([opacity_raw]), rgb_to_sh_dc(np.array([rgb]))[:, None, :])


def _empty() -> GaussianCloud:
    return GaussianCloud(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0, 4)), np.zeros(0),
                         np.zeros((0, 1, 3)))


def test_no_gaussians_renders_background(renderer):
    cam = Camera(40, 24, 30.0, 30.0, 20.0, 12.0, np.eye(4), (0.25, 0.5, 0.75))
    renderer.set_scene(_empty())
    res = renderer.render(cam)
    assert res.image.shape == (24, 40, 3) and res.image.dtype == np.float32
    assert np.all(res.image == np.array([0.25, 0.5, 0.75], np.float32))
    assert np.all(res.alpha == 0)


def test_zero_opacity_renders_background_exactly(renderer):
    cloud = random_cloud(500, seed=2)
    cloud.opacity_raw[:] = -1e4  # sigmoid -> 0
    cam = head_camera(48, distance=3.0, background=(0.1, 0.2, 0.3))
    renderer.set_scene(cloud)
    res = renderer.render(cam)
    assert np.all(res.image == np.array([0.1, 0.2, 0.3], np.float32))
    assert np.all(res.alpha == 0)


def test_one_gaussian_is_the_ellipse_computed_by_hand(renderer):
    fx, fy, z = 40.0, 44.0, 2.0
    cam = Camera(64, 64, fx, fy, 32.0, 32.0, np.eye(4), (0.1, 0.2, 0.3))
    u0, v0 = 20.0, 22.5  # where the centre projects
    x, y = (u0 - 32.0) * z / fx, (v0 - 32.0) * z / fy
    sx, sy, sz = 0.1, 0.06, 0.001
    cloud = _one([x, y, z], [sx, sy, sz], 1.5, [1.0, 0.5, 0.25])
    renderer.set_scene(cloud)
    res = renderer.render(cam)

    # 2D covariance J Sigma J^T with J = [[fx/z, 0, -fx x/z^2], [0, fy/z, -fy y/z^2]], Sigma diagonal.
    s = np.array(cloud.log_scales[0], np.float64)
    sx, sy, sz = np.exp(s)
    j = np.array([[fx / z, 0, -fx * x / z**2], [0, fy / z, -fy * y / z**2]])
    cov = j @ np.diag([sx**2, sy**2, sz**2]) @ j.T + 0.3 * np.eye(2)
    inv = np.linalg.inv(cov)
    opacity = 1 / (1 + np.exp(-1.5))
    yy, xx = np.mgrid[0:64, 0:64]
    d = np.stack([u0 - xx, v0 - yy], -1)
    power = -0.5 * np.einsum("...i,ij,...j->...", d, inv, d)
    alpha = np.minimum(0.99, opacity * np.exp(power))
    # The tile rect: radius = ceil(3 sqrt(lambda_max)) around the centre, in 16-pixel tiles.
    lam = np.linalg.eigvalsh(cov).max()
    r = np.ceil(3 * np.sqrt(lam))
    tx0, tx1 = int(np.floor((u0 - r) / 16)), int(np.floor((u0 + r + 15) / 16))
    ty0, ty1 = int(np.floor((v0 - r) / 16)), int(np.floor((v0 + r + 15) / 16))
    in_rect = (xx >= 16 * tx0) & (xx < 16 * tx1) & (yy >= 16 * ty0) & (yy < 16 * ty1)
    drawn = in_rect & (alpha >= 1 / 255)
    bg = np.array([0.1, 0.2, 0.3])
    lit = alpha[..., None] * np.array([1.0, 0.5, 0.25]) + (1 - alpha[..., None]) * bg
    expected = np.where(drawn[..., None], lit, bg)
    assert drawn.sum() > 50 and (~drawn).sum() > 1000
    np.testing.assert_allclose(res.image, expected, atol=2e-6)
    assert np.all(res.image[~drawn] == bg.astype(np.float32))  # exactly the background
    np.testing.assert_allclose(res.alpha, np.where(drawn, alpha, 0.0), atol=2e-6)


@pytest.mark.parametrize("degree", [0, 1, 2, 3])
def test_random_cloud_matches_torch_reference(renderer, degree):
    cloud = random_cloud(400, sh_degree=degree, seed=10 + degree)
    w2c = look_at([0.6, -0.4, -0.2], [0.0, 0.1, 3.0])
    cam = Camera(56, 40, 50.0, 46.0, 28.3, 19.6, w2c, (0.2, 0.1, 0.05))
    renderer.set_scene(cloud)
    res = renderer.render(cam)
    img, alpha = reference_render(cloud, cam)
    diff = np.abs(res.image - img)
    # A float32-vs-float64 flip at the 1/255 threshold moves a pixel by ~1e-3 at most; none expected.
    assert np.quantile(diff, 0.999) < 1e-4 and diff.max() < 1e-2
    assert np.abs(res.alpha - alpha).max() < 1e-2


def test_head_matches_torch_reference(renderer):
    cloud = synthetic_head(2000, seed=1)
    cam = head_camera(48, background=(0.0, 0.3, 0.0))
    renderer.set_scene(cloud)
    res = renderer.render(cam)
    img, _ = reference_render(cloud, cam)
    diff = np.abs(res.image - img)
    assert np.quantile(diff, 0.999) < 1e-4 and diff.max() < 1e-2


def test_non_finite_gaussians_are_culled(renderer):
    base = random_cloud(300, sh_degree=1, seed=3)
    bad = random_cloud(8, sh_degree=1, seed=4)
    bad.means[0, 0] = np.nan
    bad.means[1, 2] = np.inf
    bad.log_scales[2, 1] = np.inf
    bad.log_scales[3, 0] = 1e30  # exp overflows to inf
    bad.quats[4] = np.nan
    bad.quats[5] = 0.0  # normalising divides by zero
    bad.opacity_raw[6] = np.nan
    bad.sh[7, 2, 1] = -np.inf
    cam = head_camera(48, distance=3.0, background=(0.3, 0.3, 0.3))
    renderer.set_scene(base)
    clean = renderer.render(cam).image
    renderer.set_scene(GaussianCloud.concat([base, bad]))
    dirty = renderer.render(cam)
    assert renderer.last_stats.num_visible <= 300
    assert np.array_equal(dirty.image, clean)


def _one_tile_crowd(n: int, seed: int = 0) -> tuple[GaussianCloud, Camera]:
    """n tiny faint Gaussians centred on pixel centres of a 16x16 image (one tile): each reaches
    alpha >= 1/255 only at its own pixel, so no pixel saturates and every entry matters."""
    rng = np.random.default_rng(seed)
    cam = Camera(16, 16, 16.0, 16.0, 8.0, 8.0, np.eye(4), (0.05, 0.1, 0.15))
    u = rng.integers(0, 16, n).astype(np.float64)
    v = rng.integers(0, 16, n).astype(np.float64)
    z = rng.uniform(2.0, 4.0, n)
    means = np.stack([(u - 8) * z / 16, (v - 8) * z / 16, z], 1)
    opacity = rng.uniform(0.006, 0.012, n)  # alpha one pixel away is below 1/255
    sh = rgb_to_sh_dc(rng.uniform(0, 1, (n, 3)))[:, None, :]
    cloud = GaussianCloud(means, np.full((n, 3), np.log(1e-4)), np.tile([1.0, 0, 0, 0], (n, 1)),
                          np.log(opacity / (1 - opacity)), sh)
    return cloud, cam


def test_tile_with_more_than_65535_gaussians(renderer):
    cloud, cam = _one_tile_crowd(70_000)
    renderer.set_scene(cloud)
    res = renderer.render(cam)
    assert renderer.last_stats.num_intersections == 70_000  # one tile's list, past the loop limit
    img, alpha = reference_render(cloud, cam)
    np.testing.assert_allclose(res.image, img, atol=1e-5)
    np.testing.assert_allclose(res.alpha, alpha, atol=1e-5)
    # Gaussians past entry 65,535 of the list change the image: the walk did not stop early.
    assert res.alpha.min() > 0.5


def test_pair_keys_and_grown_buffers_give_the_same_image():
    from pdgs.player.gpu.layouts import LIST_ROW
    from pdgs.player.gpu.renderer import GpuRenderer

    cloud = synthetic_head(3000, seed=2)
    cam = head_camera(64)
    r = GpuRenderer()
    r.set_scene(cloud)
    reference = r.render(cam).image
    r.force_pairs = True
    assert np.array_equal(r.render(cam).image, reference)
    r.force_pairs = False
    small = GpuRenderer()
    small.set_scene(cloud)
    small._grow(LIST_ROW)  # far fewer entries than the frame needs: it must grow and re-render
    img = small.render(cam).image
    assert small.last_stats.renders == 2 and small.capacity >= small.last_stats.num_intersections
    assert np.array_equal(img, reference)


def test_timings_and_render_cloud():
    from pdgs.player.gpu.context import get_device, has_timestamps
    from pdgs.player.gpu.renderer import STAGES, GpuRenderer, render_cloud

    cloud = synthetic_head(1000)
    cam = head_camera(32)
    img = render_cloud(cloud, cam)
    assert img.shape == (32, 32, 3) and img.dtype == np.float32
    if not has_timestamps(get_device()):
        pytest.skip("adapter has no timestamp queries")
    r = GpuRenderer(timing=True)
    r.set_scene(cloud)
    res = r.render(cam)
    assert set(res.timings_ms) == set(STAGES) | {"total"}
    assert all(v >= 0 for v in res.timings_ms.values())
    assert np.array_equal(res.image, img)
