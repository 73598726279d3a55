"""NIQE (Mittal, Soundararajan, Bovik 2013, "Making a completely blind image quality analyzer") in
numpy: natural-scene statistics of 96x96 patches at 2 scales against a pristine-image Gaussian model.

The pristine model (mu [36], cov [36, 36]) is data, not code: it comes from a file the user gives
(--niqe-params: the official MATLAB `modelparameters.mat`, or basicsr's `niqe_pris_params.npz`) or
from an installed basicsr; with neither, NIQE is "not computed". Lower is better."""

from __future__ import annotations

import importlib.util
import math
import os
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from pdgs.errors import PdgsError
from pdgs.eval.metrics.result import NotComputed

BLOCK = 96  # patch size of the official code (and of the pristine model: use the same)
NO_PARAMS = "no NIQE pristine parameters (give --niqe-params FILE)"
# AGGD shape search grid of the reference code: 0.2, 0.201, ..., 10
_ALPHA = np.arange(0.2, 10.001, 0.001)
_RATIO: np.ndarray | None = None  # Gamma(2/a)^2 / (Gamma(1/a) Gamma(3/a)) over _ALPHA, built once


@dataclass(frozen=True)
class NiqeParams:
    """The pristine multivariate Gaussian: mu [36], cov [36, 36]; window [7, 7] the MSCN weights."""

    mu: np.ndarray
    cov: np.ndarray
    window: np.ndarray


def gaussian_window(size: int = 7, sigma: float = 7 / 6) -> np.ndarray:
    """MATLAB fspecial('gaussian', size, sigma): [size, size], sums to 1."""
    r = np.arange(size) - (size - 1) / 2
    g = np.exp(-(r[:, None] ** 2 + r[None, :] ** 2) / (2 * sigma**2))
    return g / g.sum()


def load_niqe_params(path: str | os.PathLike) -> NiqeParams:
    """Read a pristine model: .npz (mu_pris_param, cov_pris_param[, gaussian_window]) or MATLAB .mat
    (mu_prisparam, cov_prisparam; needs scipy)."""
    path = Path(path)
    if not path.is_file():
        raise PdgsError(f"NIQE parameter file not found: {path}")
    if path.suffix.lower() == ".mat":
        try:
            from scipy.io import loadmat
        except ImportError as e:
            raise PdgsError(f"reading {path.name} needs scipy; or convert it to .npz (mu_pris_param, "
                            "cov_pris_param)") from e
        d = loadmat(str(path))
    else:
        d = dict(np.load(path))
    mu = next((d[k] for k in ("mu_pris_param", "mu_prisparam") if k in d), None)
    cov = next((d[k] for k in ("cov_pris_param", "cov_prisparam") if k in d), None)
    if mu is None or cov is None:
        raise PdgsError(f"{path}: no mu_pris_param / cov_pris_param arrays (found {sorted(d)})")
    mu, cov = np.asarray(mu, np.float64).reshape(-1), np.asarray(cov, np.float64)
    if mu.shape != (36,) or cov.shape != (36, 36):
        raise PdgsError(f"{path}: expected mu [36] and cov [36, 36], got {mu.shape} and {cov.shape}")
    win = np.asarray(d["gaussian_window"], np.float64) if "gaussian_window" in d else gaussian_window()
    return NiqeParams(mu, cov, win)


def find_niqe_params() -> Path | None:
    """basicsr's shipped parameter file when basicsr is installed (located without importing it:
    basicsr imports torch)."""
    spec = importlib.util.find_spec("basicsr")
    for root in (spec.submodule_search_locations or []) if spec else []:
        p = Path(root) / "metrics" / "niqe_pris_params.npz"
        if p.is_file():
            return p
    return None


def _ratio_table() -> np.ndarray:
    global _RATIO
    if _RATIO is None:
        g = np.vectorize(math.gamma)
        _RATIO = g(2 / _ALPHA) ** 2 / (g(1 / _ALPHA) * g(3 / _ALPHA))
    return _RATIO


def aggd_fit(x: np.ndarray) -> tuple[float, float, float]:
    """Asymmetric generalised Gaussian fit by moment matching (Lasmar et al.): (alpha, beta_l, beta_r)."""
    x = np.asarray(x, np.float64).reshape(-1)
    left, right = x[x < 0], x[x > 0]
    if len(left) == 0 or len(right) == 0:
        return math.nan, math.nan, math.nan
    lstd, rstd = math.sqrt(np.mean(left**2)), math.sqrt(np.mean(right**2))
    gam = lstd / rstd
    rhat = np.mean(np.abs(x)) ** 2 / np.mean(x**2)
    rnorm = rhat * (gam**3 + 1) * (gam + 1) / (gam**2 + 1) ** 2
    alpha = float(_ALPHA[np.argmin((_ratio_table() - rnorm) ** 2)])
    k = math.sqrt(math.gamma(1 / alpha) / math.gamma(3 / alpha))
    return alpha, lstd * k, rstd * k


def block_features(block: np.ndarray) -> list[float]:
    """18 features of one MSCN patch [h, w]: GGD-like (alpha, mean beta) of the coefficients, then
    (alpha, mean, beta_l, beta_r) of the products with the 4 neighbours (circular shifts, as the
    reference code does)."""
    alpha, bl, br = aggd_fit(block)
    feat = [alpha, (bl + br) / 2]
    for shift in ((0, 1), (1, 0), (1, 1), (1, -1)):
        a, bl, br = aggd_fit(block * np.roll(block, shift, axis=(0, 1)))
        mean = (br - bl) * math.gamma(2 / a) / math.gamma(1 / a) if math.isfinite(a) else math.nan
        feat += [a, mean, bl, br]
    return feat


def mscn(img: np.ndarray, window: np.ndarray) -> np.ndarray:
    """Mean-subtracted contrast-normalised coefficients of a gray image [H, W] in 0-255 (C = 1)."""
    mu = cv2.filter2D(img, cv2.CV_64F, window, borderType=cv2.BORDER_REPLICATE)
    var = cv2.filter2D(img * img, cv2.CV_64F, window, borderType=cv2.BORDER_REPLICATE) - mu * mu
    return (img - mu) / (np.sqrt(np.abs(var)) + 1)


def _cubic(x: np.ndarray) -> np.ndarray:
    ax = np.abs(x)
    return ((1.5 * ax**3 - 2.5 * ax**2 + 1) * (ax <= 1)
            + (-0.5 * ax**3 + 2.5 * ax**2 - 4 * ax + 2) * ((ax > 1) & (ax <= 2)))


def _resize_axis(img: np.ndarray, axis: int, scale: float) -> np.ndarray:
    n = img.shape[axis]
    out = int(math.ceil(n * scale))
    width = 4.0 / scale if scale < 1 else 4.0  # antialiasing widens the kernel when shrinking
    u = np.arange(1, out + 1) / scale + 0.5 * (1 - 1 / scale)
    left = np.floor(u - width / 2)
    idx = left[:, None] + np.arange(int(math.ceil(width)) + 2)[None]  # 1-based, MATLAB style
    w = scale * _cubic((u[:, None] - idx) * scale) if scale < 1 else _cubic(u[:, None] - idx)
    w /= w.sum(axis=1, keepdims=True)
    mirror = np.concatenate([np.arange(n), np.arange(n - 1, -1, -1)])  # symmetric border
    idx = mirror[np.mod(idx.astype(np.int64) - 1, 2 * n)]
    moved = np.moveaxis(img, axis, 0)
    res = np.einsum("op,op...->o...", w, moved[idx])
    return np.moveaxis(res, 0, axis)


def imresize_matlab(img: np.ndarray, scale: float) -> np.ndarray:
    """MATLAB imresize(img, scale) (bicubic, antialiased) of a float image [H, W]."""
    return _resize_axis(_resize_axis(img, 0, scale), 1, scale)


def to_gray255(img: np.ndarray, convert_to: str = "y") -> np.ndarray:
    """RGB [H, W, 3] (uint8, or float in [0, 1]) or gray [H, W] -> float [H, W] in 0-255, rounded as the
    reference does. "y": MATLAB rgb2ycbcr's luma (16-235, basicsr's default); "gray": rgb2gray."""
    img = np.asarray(img)
    x = img.astype(np.float64) / 255.0 if img.dtype == np.uint8 else img.astype(np.float64)
    if x.ndim == 3:
        r, g, b = x[..., 0], x[..., 1], x[..., 2]
        if convert_to == "y":
            x = (65.481 * r + 128.553 * g + 24.966 * b + 16.0) / 255.0
        elif convert_to == "gray":
            x = 0.298936 * r + 0.587043 * g + 0.114021 * b
        else:
            raise ValueError(f"convert_to must be 'y' or 'gray', got {convert_to!r}")
    return np.round(x * 255.0)


def niqe_features(gray: np.ndarray, window: np.ndarray) -> np.ndarray:
    """Patch features [n_blocks, 36] of a gray image [H, W] in 0-255: 18 at full scale (96x96 patches)
    then 18 at half scale (the same patches, 48x48)."""
    h, w = gray.shape
    nh, nw = h // BLOCK, w // BLOCK
    if nh == 0 or nw == 0:
        raise ValueError(f"NIQE needs an image of at least {BLOCK}x{BLOCK}, got {w}x{h}")
    img = gray[:nh * BLOCK, :nw * BLOCK].astype(np.float64)
    scales = []
    for scale in (1, 2):
        m = mscn(img, window)
        b = BLOCK // scale
        scales.append([block_features(m[i * b:(i + 1) * b, j * b:(j + 1) * b])
                       for j in range(nw) for i in range(nh)])
        if scale == 1:
            img = imresize_matlab(img / 255.0, 0.5) * 255.0
    return np.concatenate([np.array(s) for s in scales], axis=1)


def niqe(img: np.ndarray, params: NiqeParams | str | os.PathLike | None = None,
         convert_to: str = "y") -> float | NotComputed:
    """NIQE of one image (RGB [H, W, 3] or gray [H, W]): sqrt((mu_p - mu_d)^T ((cov_p + cov_d) / 2)^+
    (mu_p - mu_d)) between the pristine model and the Gaussian fitted to the image's patch features.
    `params`: a NiqeParams, a parameter file, or None for basicsr's file when installed."""
    if params is None:
        params = find_niqe_params()
        if params is None:
            return NotComputed(NO_PARAMS)
    if not isinstance(params, NiqeParams):
        params = load_niqe_params(params)
    feat = niqe_features(to_gray255(img, convert_to), params.window)
    mu_d = np.nanmean(feat, axis=0)
    clean = feat[~np.isnan(feat).any(axis=1)]
    if len(clean) < 2:
        return NotComputed("too few image patches with finite NIQE features")
    cov_d = np.cov(clean, rowvar=False)
    d = params.mu - mu_d
    return float(np.sqrt(d @ np.linalg.pinv((params.cov + cov_d) / 2) @ d))
