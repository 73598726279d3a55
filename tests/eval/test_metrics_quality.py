"""BRISQUE and NIQE (known inputs, a test-built pristine model, the official one when given by
PDGS_NIQE_PARAMS), and the not-computed reasons of LPIPS and SyncNet."""

from __future__ import annotations

import math
import os

import cv2
import numpy as np
import pytest

from pdgs.errors import PdgsError
from pdgs.eval.metrics import niqe as niqe_mod
from pdgs.eval.metrics.niqe import (
    NiqeParams,
    aggd_fit,
    gaussian_window,
    imresize_matlab,
    load_niqe_params,
    mscn,
    niqe,
    niqe_features,
    to_gray255,
)
from pdgs.eval.metrics.quality import brisque, brisque_unavailable, lpips_not_computed_reason, syncnet_not_computed
from pdgs.eval.metrics.result import NotComputed

from media import FACE_VIDEO, SHARED, needs_shared

HDTF = SHARED / "video" / "hdtf_katiehill_8s.mp4"


def _frames(clip, idx):
    """Frames `idx` of a video as RGB uint8 [H, W, 3]."""
    cap = cv2.VideoCapture(str(clip))
    out = {}
    try:
        for i in range(max(idx) + 1):
            ok, bgr = cap.read()
            assert ok, f"frame {i} of {clip} did not decode"
            if i in idx:
                out[i] = np.ascontiguousarray(bgr[:, :, ::-1])
    finally:
        cap.release()
    return [out[i] for i in idx]


def _degrade(rgb, blur=3.0, noise=12.0, seed=0):
    x = cv2.GaussianBlur(rgb, (0, 0), blur).astype(np.float64)
    x += np.random.default_rng(seed).normal(0, noise, x.shape)
    return np.clip(x, 0, 255).astype(np.uint8)


def test_brisque_sharp_better_than_degraded():
    if brisque_unavailable() is not None:
        pytest.skip(brisque_unavailable().message)
    (frame,) = _frames(FACE_VIDEO, [0])
    # blur alone: the rendered frame is smooth already, and BRISQUE scores added noise on it as "natural"
    sharp, bad = brisque(frame), brisque(cv2.GaussianBlur(frame, (0, 0), 3.0))
    assert math.isfinite(sharp) and math.isfinite(bad)
    assert sharp + 10 < bad
    with pytest.raises(ValueError):
        brisque(frame.astype(np.float32))


def test_brisque_missing_package_reason(monkeypatch):
    from pdgs.eval.metrics import quality

    real = quality.importlib.util.find_spec
    monkeypatch.setattr(quality.importlib.util, "find_spec", lambda name: None if name == "brisque" else real(name))
    r = brisque(np.zeros((8, 8, 3), np.uint8))
    assert isinstance(r, NotComputed) and r.reason == "install brisque==0.2.0"


def test_aggd_fit_recovers_gaussian_and_laplacian():
    rng = np.random.default_rng(0)
    a, bl, br = aggd_fit(rng.normal(0, 2.0, 200_000))
    assert a == pytest.approx(2.0, abs=0.05)
    # alpha = 2: density exp(-(x / beta)^2), so beta = sigma sqrt(2)
    assert bl == pytest.approx(2 * math.sqrt(2), rel=0.03) and br == pytest.approx(2 * math.sqrt(2), rel=0.03)
    a, bl, br = aggd_fit(rng.laplace(0, 1.5, 200_000))
    assert a == pytest.approx(1.0, abs=0.05)
    assert bl == pytest.approx(1.5, rel=0.03) and br == pytest.approx(1.5, rel=0.03)
    # asymmetric: a wider right side
    x = rng.normal(0, 1, 200_000)
    x[x > 0] *= 3
    a, bl, br = aggd_fit(x)
    assert br / bl == pytest.approx(3.0, rel=0.05)


def test_mscn_and_resize_known_inputs():
    w = gaussian_window()
    assert w.shape == (7, 7) and w.sum() == pytest.approx(1.0) and w[3, 3] == w.max()
    np.testing.assert_allclose(mscn(np.full((20, 20), 77.0), w), 0.0, atol=1e-9)
    const = imresize_matlab(np.full((15, 20), 0.3), 0.5)
    assert const.shape == (8, 10)
    np.testing.assert_allclose(const, 0.3, atol=1e-12)
    # the cubic kernel reproduces a ramp: output j (1-based) samples the input at 2j - 0.5
    ramp = np.tile(np.arange(1, 33, dtype=float), (4, 1))
    out = imresize_matlab(ramp, 0.5)
    np.testing.assert_allclose(out[:, 3:-3], np.tile(2 * np.arange(4, 14) - 0.5, (2, 1)), atol=1e-9)


def test_niqe_features_shape():
    rng = np.random.default_rng(0)
    gray = np.round(cv2.GaussianBlur(rng.uniform(0, 255, (200, 300)), (0, 0), 1.0))
    f = niqe_features(gray, gaussian_window())
    assert f.shape == (2 * 3, 36) and np.isfinite(f).all()  # 2 x 3 blocks of 96, the rest cropped
    with pytest.raises(ValueError):
        niqe_features(np.zeros((50, 300)), gaussian_window())
    assert to_gray255(np.full((2, 2, 3), 255, np.uint8)).max() == 235  # MATLAB luma: 16-235


def test_niqe_without_params_is_not_computed(monkeypatch):
    monkeypatch.setattr(niqe_mod, "find_niqe_params", lambda: None)
    r = niqe(np.zeros((96, 96, 3), np.uint8))
    assert isinstance(r, NotComputed)
    assert r.message == "not computed: no NIQE pristine parameters (give --niqe-params FILE)"


def test_niqe_param_file_errors(tmp_path):
    with pytest.raises(PdgsError, match="not found"):
        load_niqe_params(tmp_path / "none.npz")
    np.savez(tmp_path / "bad.npz", mu=np.zeros(36))
    with pytest.raises(PdgsError, match="mu_pris_param"):
        load_niqe_params(tmp_path / "bad.npz")


def test_niqe_with_a_test_built_model(tmp_path):
    # a "pristine" model from sharp frames of the clip itself; a held-out sharp frame must then score
    # better than the same frame degraded
    model_frames = _frames(FACE_VIDEO, list(range(0, 110, 10)))
    feats = np.concatenate([niqe_features(to_gray255(f), gaussian_window()) for f in model_frames[:-1]])
    path = tmp_path / "pris.npz"
    np.savez(path, mu_pris_param=feats.mean(0)[None], cov_pris_param=np.cov(feats, rowvar=False))
    params = load_niqe_params(path)
    held_out = model_frames[-1]
    sharp, bad = niqe(held_out, params), niqe(_degrade(held_out), params)
    assert math.isfinite(sharp) and sharp < bad
    assert niqe(held_out, path) == pytest.approx(sharp)
    assert isinstance(params, NiqeParams)


@pytest.mark.skipif(not os.environ.get("PDGS_NIQE_PARAMS"), reason="set PDGS_NIQE_PARAMS to the official "
                    "pristine parameters (basicsr's niqe_pris_params.npz or MATLAB modelparameters.mat)")
@needs_shared
def test_niqe_official_params():
    (frame,) = _frames(HDTF, [0])  # the frame basicsr's reference value below was computed on
    params = load_niqe_params(os.environ["PDGS_NIQE_PARAMS"])
    sharp, bad = niqe(frame, params), niqe(cv2.GaussianBlur(frame, (0, 0), 3), params)
    # basicsr's float64 path gives 4.8313 on this frame (its float32 default 4.8133)
    assert sharp == pytest.approx(4.831, abs=0.01)
    assert bad > sharp + 3


def test_learned_metrics_report_reasons():
    assert lpips_not_computed_reason() == "not computed: LPIPS needs AlexNet weights (give --lpips-weights)"
    s = syncnet_not_computed()
    assert isinstance(s, NotComputed) and "syncnet_v2 weights" in s.reason
    assert str(NotComputed(lpips_not_computed_reason())) == \
        "not computed (LPIPS needs AlexNet weights (give --lpips-weights))"


def test_niqe_reads_matlab_mat_names(tmp_path):
    sio = pytest.importorskip("scipy.io")
    rng = np.random.default_rng(1)
    a = rng.normal(size=(36, 36))
    sio.savemat(tmp_path / "modelparameters.mat", {"mu_prisparam": rng.normal(size=(1, 36)),
                                                     "cov_prisparam": a @ a.T})
    p = load_niqe_params(tmp_path / "modelparameters.mat")
    assert p.mu.shape == (36,) and p.cov.shape == (36, 36) and p.window.shape == (7, 7)
