"""The Gaussian cloud as plain numpy arrays: the exchange type between PLY files, the torch
trainer and the wgpu player. Parameters are stored raw (before activation), as the 3DGS PLY does.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

SH_C0 = 0.28209479177387814


def sh_coeff_count(degree: int) -> int:
    return (degree + 1) ** 2


def sh_degree_from_count(count: int) -> int:
    degree = int(round(np.sqrt(count))) - 1
    if degree < 0 or degree > 3 or sh_coeff_count(degree) != count:
        raise ValueError(f"{count} SH coefficients per channel is not a degree 0-3 expansion")
    return degree


@dataclass
class GaussianCloud:
    """N anisotropic Gaussians.

    means:        [N, 3] float32, world coordinates
    log_scales:   [N, 3] float32, scale = exp(log_scale)
    quats:        [N, 4] float32, (w, x, y, z), not necessarily normalised
    opacity_raw:  [N]    float32, opacity = sigmoid(raw)
    sh:           [N, K, 3] float32, K = (degree + 1)^2 real SH coefficients per RGB channel;
                  sh[:, 0] is the DC term (PLY f_dc), sh[:, 1:] the rest.
    """

    means: np.ndarray
    log_scales: np.ndarray
    quats: np.ndarray
    opacity_raw: np.ndarray
    sh: np.ndarray

    def __post_init__(self) -> None:
        self.means = np.ascontiguousarray(self.means, dtype=np.float32)
        self.log_scales = np.ascontiguousarray(self.log_scales, dtype=np.float32)
        self.quats = np.ascontiguousarray(self.quats, dtype=np.float32)
        self.opacity_raw = np.ascontiguousarray(self.opacity_raw, dtype=np.float32).reshape(-1)
        self.sh = np.ascontiguousarray(self.sh, dtype=np.float32)
        n = self.means.shape[0]
        expected = {
            "means": (self.means, (n, 3)),
            "log_scales": (self.log_scales, (n, 3)),
            "quats": (self.quats, (n, 4)),
            "opacity_raw": (self.opacity_raw, (n,)),
        }
        for name, (arr, shape) in expected.items():
            if arr.shape != shape:
                raise ValueError(f"GaussianCloud.{name} has shape {arr.shape}, expected {shape}")
        if self.sh.ndim != 3 or self.sh.shape[0] != n or self.sh.shape[2] != 3:
            raise ValueError(f"GaussianCloud.sh has shape {self.sh.shape}, expected [{n}, K, 3]")
        sh_degree_from_count(self.sh.shape[1])

    def __len__(self) -> int:
        return self.means.shape[0]

    @property
    def sh_degree(self) -> int:
        return sh_degree_from_count(self.sh.shape[1])

    def subset(self, index: np.ndarray) -> GaussianCloud:
        return GaussianCloud(
            self.means[index], self.log_scales[index], self.quats[index],
            self.opacity_raw[index], self.sh[index],
        )

    @staticmethod
    def concat(clouds: list[GaussianCloud]) -> GaussianCloud:
        degree = max(c.sh_degree for c in clouds)
        k = sh_coeff_count(degree)
        shs = []
        for c in clouds:
            pad = np.zeros((len(c), k, 3), np.float32)
            pad[:, : c.sh.shape[1]] = c.sh
            shs.append(pad)
        return GaussianCloud(
            np.concatenate([c.means for c in clouds]),
            np.concatenate([c.log_scales for c in clouds]),
            np.concatenate([c.quats for c in clouds]),
            np.concatenate([c.opacity_raw for c in clouds]),
            np.concatenate(shs),
        )


def rgb_to_sh_dc(rgb: np.ndarray) -> np.ndarray:
    """Colour in [0, 1] -> the DC coefficient that renders it (colour = C0 * dc + 0.5)."""
    return (np.asarray(rgb, np.float32) - 0.5) / SH_C0
