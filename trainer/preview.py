"""Pictures of a training run: real | rendered | difference strips and the loss curves."""

from __future__ import annotations

import os

import numpy as np

from pdgs.atomic import atomic_path
from pdgs.pixels import to_rgb8


def comparison_strip(rows: list[tuple[np.ndarray, np.ndarray]]) -> np.ndarray:
    """rows of (real [H,W,3], rendered [H,W,3]) floats -> uint8 image, each row real | rendered |
    4 x |difference|."""
    out = []
    for real, rendered in rows:
        diff = np.clip(4.0 * np.abs(real - rendered), 0, 1)
        out.append(np.concatenate([real, rendered, diff], 1))
    return to_rgb8(np.concatenate(out, 0))


def plot_losses(history: list[dict], path: str | os.PathLike) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if not history:
        return
    steps = np.array([h["step"] for h in history])
    keys = [k for k in ("loss", "image", "landmark", "mesh", "alpha") if any(k in h for h in history)]
    fig, axes = plt.subplots(1, 2, figsize=(11, 3.6))
    for k in keys:
        vals = np.array([h.get(k, np.nan) for h in history], float)
        axes[0].plot(steps, vals, label=k, lw=1)
    axes[0].set_yscale("log")
    axes[0].set_xlabel("step")
    axes[0].legend(fontsize=8)
    axes[0].set_title("losses")
    axes[1].plot(steps, [h.get("psnr", np.nan) for h in history], lw=1, color="tab:green", label="train PSNR")
    test = [(h["step"], h["test_psnr"]) for h in history if "test_psnr" in h]
    if test:
        axes[1].plot(*zip(*test, strict=True), "o-", color="tab:red", label="test frame PSNR")
    axes[1].set_xlabel("step")
    axes[1].set_ylabel("dB")
    axes[1].legend(fontsize=8)
    axes[1].set_title("PSNR")
    fig.tight_layout()
    with atomic_path(path, suffix=".png") as tmp:
        fig.savefig(tmp, dpi=90)
    plt.close(fig)
