"""Deterministic synthetic scenes for tests, benchmarks and the shipped demo scene: random clouds
in front of a camera, and a dense synthetic head-and-shoulders of the size a real avatar has."""

from __future__ import annotations

import numpy as np

from pdgs.camera import Camera, look_at
from pdgs.gaussians import GaussianCloud, rgb_to_sh_dc, sh_coeff_count


def _random_quats(rng: np.random.Generator, n: int) -> np.ndarray:
    q = rng.normal(size=(n, 4)).astype(np.float32)
    return q * rng.uniform(0.5, 2.0, size=(n, 1)).astype(np.float32)  # unnormalised on purpose


def random_cloud(n: int, sh_degree: int = 0, seed: int = 0, extent: float = 1.0,
                 depth: float = 3.0, scale_range=(0.01, 0.15), opacity_range=(-2.0, 3.0)) -> GaussianCloud:
    """n Gaussians scattered in a box of half-size `extent` centred at z = `depth`."""
    rng = np.random.default_rng(seed)
    means = rng.uniform(-extent, extent, size=(n, 3)).astype(np.float32)
    means[:, 2] += depth
    log_scales = np.log(rng.uniform(*scale_range, size=(n, 3))).astype(np.float32)
    k = sh_coeff_count(sh_degree)
    sh = np.zeros((n, k, 3), np.float32)
    sh[:, 0] = rgb_to_sh_dc(rng.uniform(0, 1, size=(n, 3)))
    if k > 1:
        sh[:, 1:] = rng.normal(0, 0.3, size=(n, k - 1, 3))
    opacity = rng.uniform(*opacity_range, size=n).astype(np.float32)
    return GaussianCloud(means, log_scales, _random_quats(rng, n), opacity, sh)


def synthetic_head(n: int, seed: int = 0, sh_degree: int = 0) -> GaussianCloud:
    """A dense head (ellipsoid shell with a face-coloured front), neck and shoulders, and a
    background layer: n Gaussians of the sizes a trained 3DGS avatar has, many overlapping per
    pixel. Units: metres, head centred at the origin, y down (OpenCV world)."""
    rng = np.random.default_rng(seed)
    n_head, n_torso = int(n * 0.6), int(n * 0.3)
    n_bg = n - n_head - n_torso
    # Head: points near an ellipsoid surface (radii 0.08, 0.11, 0.10), some inside.
    d = rng.normal(size=(n_head, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    r = rng.uniform(0.85, 1.02, size=(n_head, 1)) ** 0.5
    head = d * r * np.array([0.08, 0.11, 0.10])
    skin = np.array([0.85, 0.62, 0.50]) + rng.normal(0, 0.05, size=(n_head, 3))
    hair = d[:, 1] < -0.2  # top of the head (y down)
    skin[hair] = np.array([0.18, 0.12, 0.08]) + rng.normal(0, 0.03, size=(int(hair.sum()), 3))
    # Torso: a wide half-cylinder below the head.
    t = rng.uniform(-np.pi / 2, np.pi / 2, n_torso)
    torso = np.stack([0.2 * np.sin(t) * rng.uniform(0.9, 1.0, n_torso),
                      rng.uniform(0.12, 0.35, n_torso),
                      -0.1 * np.cos(t) + 0.02], axis=1)
    shirt = np.array([0.2, 0.3, 0.55]) + rng.normal(0, 0.04, size=(n_torso, 3))
    # Background: a plane behind the subject.
    bg = np.stack([rng.uniform(-0.45, 0.45, n_bg), rng.uniform(-0.45, 0.45, n_bg),
                   np.full(n_bg, 0.35) + rng.normal(0, 0.01, n_bg)], axis=1)
    wall = np.array([0.75, 0.75, 0.72]) + rng.normal(0, 0.03, size=(n_bg, 3))
    means = np.concatenate([head, torso, bg]).astype(np.float32)
    colours = np.clip(np.concatenate([skin, shirt, wall]), 0, 1)
    sizes = np.concatenate([rng.uniform(0.004, 0.012, size=(n_head, 3)),
                            rng.uniform(0.006, 0.02, size=(n_torso, 3)),
                            rng.uniform(0.01, 0.03, size=(n_bg, 3))])
    k = sh_coeff_count(sh_degree)
    sh = np.zeros((n, k, 3), np.float32)
    sh[:, 0] = rgb_to_sh_dc(colours)
    if k > 1:
        sh[:, 1:] = rng.normal(0, 0.05, size=(n, k - 1, 3))
    opacity = rng.uniform(0.0, 4.0, size=n).astype(np.float32)
    return GaussianCloud(means, np.log(sizes).astype(np.float32), _random_quats(rng, n), opacity, sh)


def head_camera(size: int = 512, distance: float = 0.6, background=(0.0, 0.0, 0.0)) -> Camera:
    """A frontal camera on the synthetic head, framing head and shoulders."""
    f = size * 1.2
    w2c = look_at([0.0, 0.02, -distance], [0.0, 0.05, 0.0])
    return Camera(size, size, f, f, size / 2, size / 2, w2c, background)
