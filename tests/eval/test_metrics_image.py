"""PSNR, SSIM and the face crop box: known answers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pdgs.eval.metrics.image import crop, face_crop_box, psnr, ssim


def _img(seed=0, h=48, w=64):
    return np.random.default_rng(seed).integers(0, 256, (h, w, 3), dtype=np.uint8)


def test_psnr_identical_is_inf():
    a = _img()
    assert psnr(a, a) == math.inf
    assert psnr(a, a.copy(), mask=np.ones(a.shape[:2], bool)) == math.inf


def test_psnr_constant_error_known_answer():
    a = np.full((16, 20, 3), 0.5)
    b = a + 0.1
    assert psnr(a, b) == pytest.approx(10 * math.log10(1 / 0.01), abs=1e-9)  # 20 dB
    # uint8: an error of 5 levels everywhere
    u = np.full((8, 8, 3), 100, np.uint8)
    mse = (5 / 255) ** 2
    assert psnr(u, u + 5) == pytest.approx(10 * math.log10(1 / mse), abs=1e-9)


def test_psnr_mask_selects_pixels():
    a = np.zeros((10, 10, 3))
    b = a.copy()
    b[:5] = 0.2  # error only in the top half
    mask = np.zeros((10, 10), bool)
    mask[5:] = True
    assert psnr(a, b, mask) == math.inf
    mask[:] = False
    mask[:5] = True
    assert psnr(a, b, mask) == pytest.approx(10 * math.log10(1 / 0.04))
    assert psnr(a, b) == pytest.approx(10 * math.log10(1 / 0.02))
    with pytest.raises(ValueError):
        psnr(a, b, np.zeros((10, 10), bool))


def test_psnr_rejects_other_types_and_shapes():
    with pytest.raises(TypeError):
        psnr(np.zeros((4, 4, 3), np.int32), np.zeros((4, 4, 3), np.int32))
    with pytest.raises(ValueError):
        psnr(np.zeros((4, 4, 3)), np.zeros((4, 5, 3)))


def test_ssim_identical_is_one_and_falls_with_noise():
    yy, xx = np.mgrid[0:64, 0:64]
    a = np.stack([(xx * 4) % 256, (yy * 3) % 256, (xx + yy) * 2 % 256], 2).astype(np.uint8)  # smooth
    assert ssim(a, a) == pytest.approx(1.0, abs=1e-12)
    rng = np.random.default_rng(2)
    prev = 1.0
    for sigma in (2, 8, 25, 60):
        noisy = np.clip(a + rng.normal(0, sigma, a.shape), 0, 255).astype(np.uint8)
        s = ssim(a, noisy)
        assert s < prev
        prev = s
    assert prev < 0.5


def test_ssim_matches_scikit_image_when_installed():
    skm = pytest.importorskip("skimage.metrics")
    rng = np.random.default_rng(3)
    a = rng.random((40, 52, 3))
    b = np.clip(a + rng.normal(0, 0.1, a.shape), 0, 1)
    ref = skm.structural_similarity(a, b, channel_axis=2, data_range=1.0, gaussian_weights=True, sigma=1.5,
                                    use_sample_covariance=False)
    assert ssim(a, b) == pytest.approx(ref, abs=1e-6)


def test_face_crop_box_square_with_margin_and_clipped():
    pts = np.array([[20.0, 30.0], [40.0, 30.0], [30.0, 50.0]])  # bbox 20 wide, 20 tall, centre (30, 40)
    x0, y0, x1, y1 = face_crop_box(pts, (100, 100), margin=0.25)  # half side 10 * 1.5 = 15
    assert (x0, y0, x1, y1) == (15, 25, 46, 56)
    assert crop(np.zeros((100, 100, 3)), (x0, y0, x1, y1)).shape == (31, 31, 3)
    # a sequence gives the union box; an edge face is clipped to the image
    seq = np.stack([pts, pts + [50, 0]])
    assert face_crop_box(seq, (100, 100), 0.0)[0] == 20
    assert face_crop_box(pts - [15, 0], (100, 100), 0.5)[0] == 0
    with pytest.raises(ValueError):
        face_crop_box(np.full((3, 2), np.nan), (100, 100))
