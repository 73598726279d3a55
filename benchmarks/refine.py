"""The residual warp of the training's track passes (trainer/torso.py residual_warp), against the
ECC of before, in one run, on a prepared dataset's own frames and masks.

    .venv/bin/python benchmarks/refine.py DATASET [--frames 120] [--seed 0]

Each sampled frame t is the "render"; the "real frame" is it moved by a known random affine warp
W (real(x) = rendered(W x): a shift of up to 2 px and a linear part within 0.01 of the identity,
what a pass meets after the first), its person mask moved with it. Both estimators measure W over
the torso band below the chin (`refine_mask`) and over the head above the nose (`head_mask`), as a
pass does:

- before: cv2.findTransformECC on the whole frame, the real frame's mask given as the render's
  (ECC's input mask), as the passes did until 2026-12-24;
- now: `residual_warp`: findTransformECCWithMask, the mask on the real frame (the template), the
  render valid everywhere, on the mask's box only.

Prints, per region and estimator: milliseconds per warp (median), the error |W_est x - W x| over
the mask's pixels (px: the median over frames of its mean, its 95th percentile) and how many
frames were refused (the identity returned).
"""

from __future__ import annotations

import argparse
import statistics
import time

import cv2
import numpy as np

from pdgs.trainer.head_track import head_mask
from pdgs.trainer.prepare.dataset import load_dataset
from pdgs.trainer.prepare.topology import SUBNASALE
from pdgs.trainer.torso import (
    CHIN,
    ECC_BLUR,
    ECC_CRITERIA,
    band_start,
    plausible_residual,
    refine_mask,
    residual_warp,
)


def ecc_before(real: np.ndarray, rendered: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """The passes' estimate until 2026-12-24 (the baseline): whole frame, mask as the input's."""
    eye = np.eye(2, 3)
    if not (mask > 0).any():
        return eye
    try:
        _, warp = cv2.findTransformECC(real.astype(np.float32), rendered.astype(np.float32),
                                       eye.astype(np.float32), cv2.MOTION_AFFINE, ECC_CRITERIA, mask, ECC_BLUR)
    except cv2.error:
        return eye
    warp = warp.astype(np.float64)
    return warp if plausible_residual(warp, real.shape[0]) else eye


def mean_error(est: np.ndarray, true: np.ndarray, mask: np.ndarray) -> float:
    """Mean |est x - true x| px over the mask's pixels."""
    ys, xs = np.nonzero(mask > 0)
    x = np.stack([xs, ys, np.ones_like(xs)], 1).astype(np.float64)
    return float(np.linalg.norm(x @ (est - true).T, axis=1).mean())


def random_warp(rng: np.random.Generator) -> np.ndarray:
    w = np.eye(2, 3)
    w[:, :2] += rng.uniform(-0.01, 0.01, (2, 2))
    w[:, 2] = rng.uniform(-2.0, 2.0, 2)
    return w


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dataset")
    ap.add_argument("--frames", type=int, default=120, help="frames sampled evenly over the clip")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    ds = load_dataset(args.dataset)
    size = ds.size
    rows = np.asarray(ds.landmarks)[:, :, 1]
    y0 = band_start(rows[:, CHIN], size)
    if y0 is None:
        raise SystemExit(f"{args.dataset}: no torso band below the chin")
    rng = np.random.default_rng(args.seed)
    estimators = {"before": ecc_before, "now": residual_warp}
    stats = {(r, e): {"ms": [], "err": [], "refused": 0} for r in ("torso", "head") for e in estimators}
    frames = np.linspace(0, ds.n_frames - 1, min(args.frames, ds.n_frames)).round().astype(int)
    flags = cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP
    for t in frames:
        rendered = ds.frame(int(t)).astype(np.float32).mean(-1) / 255.0
        true = random_warp(rng)
        real = cv2.warpAffine(rendered, true, (size, size), flags=flags, borderMode=cv2.BORDER_REFLECT)
        person = cv2.warpAffine(ds.mask("person", int(t)), true, (size, size), flags=flags)
        face = cv2.warpAffine(ds.mask("face", int(t)), true, (size, size), flags=flags)
        masks = {"torso": refine_mask(person, face, y0),
                 "head": head_mask(person, face, y0, float(rows[t, SUBNASALE]))}
        for region, mask in masks.items():
            for name, fn in estimators.items():
                start = time.perf_counter()
                est = fn(real, rendered, mask)
                s = stats[(region, name)]
                s["ms"].append((time.perf_counter() - start) * 1e3)
                s["err"].append(mean_error(est, true, mask))
                s["refused"] += int(np.array_equal(est, np.eye(2, 3)))
    print(f"\n## The residual warp on {len(frames)} frames of {args.dataset} ({size} px), known warps\n")
    print("| region | estimator | ms per warp | error, median of the frames' mean (px) | 95th percentile (px) "
          "| refused |")
    print("|---|---|---|---|---|---|")
    for (region, name), s in stats.items():
        print(f"| {region} | {name} | {statistics.median(s['ms']):.1f} | {np.median(s['err']):.3f} | "
              f"{np.percentile(s['err'], 95):.3f} | {s['refused']} of {len(frames)} |")
    for region in ("torso", "head"):
        before, now = (statistics.median(stats[(region, e)]["ms"]) for e in estimators)
        print(f"\n{region}: {before / now:.1f}x faster", end="")
    print()


if __name__ == "__main__":
    main()
