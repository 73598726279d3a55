"""No-reference quality of rendered frames (BRISQUE, NIQE) and the reasons for the learned metrics
that cannot run offline (LPIPS, SyncNet) unless the user supplies their weights."""

from __future__ import annotations

import importlib.util
import warnings

import numpy as np

from pdgs.eval.metrics.niqe import NO_PARAMS, NiqeParams, find_niqe_params, load_niqe_params, niqe
from pdgs.eval.metrics.result import NotComputed

__all__ = [
    "NO_PARAMS", "NiqeParams", "brisque", "brisque_unavailable", "find_niqe_params", "load_niqe_params",
    "lpips_not_computed_reason", "niqe", "syncnet_not_computed",
]
BRISQUE_INSTALL = "install brisque==0.2.0"
_BRISQUE = None  # the loaded model: its SVM file takes ~0.1 s to parse, so load once per process


def brisque_unavailable() -> NotComputed | None:
    """None when the `brisque` package (with its shipped SVM model) is importable here."""
    if importlib.util.find_spec("brisque") is None:
        return NotComputed(BRISQUE_INSTALL)
    return None


def _model():
    global _BRISQUE
    if _BRISQUE is None:
        with warnings.catch_warnings():
            # brisque imports the deprecated scipy.ndimage.filters namespace
            warnings.simplefilter("ignore", DeprecationWarning)
            from brisque import BRISQUE

        class _Numpy2Brisque(BRISQUE):
            # brisque 0.2.0 computes some features as 1-element arrays (a mean divided by a shape
            # tuple); numpy 2 refuses float() of those, so flatten each feature before scaling.
            def scale_features(self, features):
                flat = [float(np.asarray(f, np.float64).reshape(-1)[0]) for f in features]
                return super().scale_features(flat)

        _BRISQUE = _Numpy2Brisque(url=False)
    return _BRISQUE


def brisque(img: np.ndarray) -> float | NotComputed:
    """BRISQUE score (Mittal et al. 2012; the `brisque` package's LIVE-trained SVR) of an RGB uint8
    image [H, W, 3]: about 0 (pristine) to 100 (badly distorted); lower is better."""
    missing = brisque_unavailable()
    if missing is not None:
        return missing
    img = np.asarray(img)
    if img.dtype != np.uint8 or img.ndim != 3 or img.shape[2] != 3:
        raise ValueError(f"BRISQUE takes RGB uint8 [H, W, 3], got {img.dtype} {img.shape}")
    return float(_model().score(img))


def lpips_not_computed_reason() -> str:
    """What the report says when no LPIPS weights were given (no package ships the AlexNet backbone;
    with weights the eval command uses the trainer's torch LPIPS instead of this module)."""
    return "not computed: LPIPS needs AlexNet weights (give --lpips-weights)"


def syncnet_not_computed() -> NotComputed:
    """LSE-C / LSE-D need the syncnet_v2 weights, which no package ships; no stand-in is reported."""
    return NotComputed("SyncNet LSE-C/LSE-D need the syncnet_v2 weights, which no installable package ships")
