"""What is trained is what is played: the WGSL player's image equals the torch trainer's image
(max difference at most 1/255 on at least 99.9 % of pixels) over varied scenes and cameras."""

from __future__ import annotations

import numpy as np
import pytest

from pdgs.camera import Camera, look_at
from pdgs.gaussians import GaussianCloud
from pdgs.player.gpu.context import adapter_available
from pdgs.scenes import head_camera, random_cloud, synthetic_head
from pdgs.trainer.render import render_cloud

pytestmark = pytest.mark.skipif(not adapter_available(), reason="no wgpu adapter (install mesa-vulkan-drivers)")


@pytest.fixture(scope="module")
def gpu():
    from pdgs.player.gpu.renderer import GpuRenderer

    return GpuRenderer()


def _assert_parity(gpu, cloud: GaussianCloud, cam: Camera) -> float:
    gpu.set_scene(cloud)
    played = gpu.render(cam).image
    trained = render_cloud(cloud, cam)
    diff = np.abs(played - trained).max(axis=-1)
    share = float((diff <= 1 / 255).mean())
    assert share >= 0.999, f"only {share:.4%} of pixels within 1/255 (max {diff.max():.4f})"
    return float(diff.max())


def _random_camera(rng: np.random.Generator, w: int, h: int) -> Camera:
    eye = rng.normal(0, 0.4, 3) + [0, 0, -0.5]
    target = [rng.normal(0, 0.2), rng.normal(0, 0.2), 3.0]
    up = (rng.normal(0, 0.3), -1.0, rng.normal(0, 0.1))  # rolled
    fx = rng.uniform(0.6, 1.4) * w
    fy = fx * rng.uniform(0.8, 1.25)  # non-square pixels
    cx, cy = w * rng.uniform(0.3, 0.7), h * rng.uniform(0.3, 0.7)  # off-centre principal point
    bg = tuple(rng.uniform(0, 1, 3))
    return Camera(w, h, fx, fy, cx, cy, look_at(eye, target, up), bg)


@pytest.mark.parametrize("seed,n,degree,size", [
    (0, 50, 0, (33, 17)), (1, 500, 1, (64, 48)), (2, 2000, 2, (100, 75)), (3, 4000, 3, (128, 128)),
    (4, 1500, 3, (47, 90)), (5, 8000, 1, (160, 120)),
])
def test_random_scenes(gpu, seed, n, degree, size):
    rng = np.random.default_rng(100 + seed)
    cloud = random_cloud(n, sh_degree=degree, seed=seed, scale_range=(0.005, 0.2))
    _assert_parity(gpu, cloud, _random_camera(rng, *size))


def test_dense_head(gpu):
    _assert_parity(gpu, synthetic_head(20_000, seed=3, sh_degree=1), head_camera(128, background=(1, 1, 1)))


def test_one_very_crowded_tile(gpu):
    # 20k large, faint, overlapping Gaussians all centred in the first 16x16 tile of a 48x48 image:
    # thousands per tile, saturating pixels (the stop rule) and reaching the neighbouring tiles.
    rng = np.random.default_rng(7)
    n = 20_000
    z = rng.uniform(2.0, 6.0, n)
    uv = rng.uniform(2, 14, (n, 2))
    means = np.stack([(uv[:, 0] - 24) * z / 48, (uv[:, 1] - 24) * z / 48, z], 1)
    cloud = GaussianCloud(means, np.log(rng.uniform(0.01, 0.08, (n, 3))), rng.normal(size=(n, 4)),
                          rng.uniform(-5, -2, n), rng.normal(0, 0.5, (n, 4, 3)))
    cam = Camera(48, 48, 48.0, 48.0, 24.0, 24.0, np.eye(4), (0.1, 0.2, 0.3))
    _assert_parity(gpu, cloud, cam)
