"""Tracks over time with the phoneme intervals labelled beneath them, bilabials (/p/ /b/ /m/)
highlighted: the gate figure (the Linguistic Fusion Module's mean gate activation, as in the PD-GS
paper), the test split's landmark distance and face PSNR per frame (`plot_over_phones`)."""

from __future__ import annotations

import os

import numpy as np

from pdgs.atomic import atomic_path
from pdgs.phonemes import BILABIALS, SIL, SP

BILABIAL_COLOR = "#d62728"
BILABIAL_TEXT = "#7a0000"  # a label spilling out of its narrow red box
LINE_COLOR = "#1f4e9c"
SERIES_COLORS = ("#e08a1e", "#2a9d5c", "#7b4fa0")  # a second and further series
PHONE_COLOR = "#c7d3e6"
SILENCE_COLOR = "#eeeeee"


def plot_gate(times: np.ndarray, gate: np.ndarray, intervals: list[tuple[float, float, str]],
              out_png: str | os.PathLike, title: str = "Mean gate activation") -> None:
    """times [T] seconds, gate [T] the per-frame mean gate (0-1), intervals [(start_s, end_s, label)]
    (labels in any case, stress digits allowed) -> a PNG at out_png, written atomically."""
    plot_over_phones(times, {"": gate}, intervals, out_png, title, "mean gate", unit_range=True)


def plot_over_phones(times: np.ndarray, series: dict[str, np.ndarray], intervals: list[tuple[float, float, str]],
                     out_png: str | os.PathLike, title: str, ylabel: str, unit_range: bool = False,
                     from_zero: bool = True) -> None:
    """times [T] seconds, series: legend label -> values [T] (NaN: no value at that frame; one
    unlabelled series shows no legend), intervals as `plot_gate`'s -> a PNG at out_png, written
    atomically. The value axis stays within [0, 1] where `unit_range`, else starts at 0 for values
    that are all non-negative where `from_zero` (else it spans the values: dB)."""
    import matplotlib

    matplotlib.use("Agg")  # no display on the servers; must precede pyplot
    import matplotlib.pyplot as plt
    from matplotlib.patches import Patch

    t = np.asarray(times, np.float64).reshape(-1)
    values = {k: np.asarray(v, np.float64).reshape(-1) for k, v in series.items()}
    if t.size == 0 or not values or any(v.shape != t.shape for v in values.values()):
        raise ValueError(f"times and every series must be the same non-empty [T], got {t.shape} and "
                         f"{[v.shape for v in values.values()]}")
    t0, t1 = float(t.min()), float(t.max())
    if intervals:
        t0, t1 = min(t0, min(s for s, _, _ in intervals)), max(t1, max(e for _, e, _ in intervals))
    duration = max(t1 - t0, 1e-6)
    width = float(np.clip(duration * 2.2, 8.0, 36.0))  # ~2.2 inch per second keeps labels legible

    fig, (ax, ph) = plt.subplots(2, 1, figsize=(width, 3.8), sharex=True,
                                 gridspec_kw={"height_ratios": [3, 1], "hspace": 0.05})
    try:
        for s, e, lab in intervals:
            if _norm(lab) in BILABIALS:  # shade the closures on the gate axis too
                ax.axvspan(s, e, color=BILABIAL_COLOR, alpha=0.12, lw=0)
        for (label, v), color in zip(values.items(), (LINE_COLOR, *SERIES_COLORS), strict=False):
            ax.plot(t, v, color=color, lw=1.6, label=label or None)
        every = np.concatenate(list(values.values()))
        every = every[np.isfinite(every)]
        lo, hi = (float(every.min()), float(every.max())) if every.size else (0.0, 1.0)
        pad = max(0.05, 0.1 * (hi - lo))
        if unit_range:
            ax.set_ylim(max(0.0, lo - pad) if lo >= 0 else lo - pad, min(1.0, hi + pad) if hi <= 1 else hi + pad)
        else:
            ax.set_ylim(0.0 if lo >= 0 and from_zero else lo - pad, hi + pad)
        if any(values):
            ax.legend(loc="upper left", fontsize=8)
        ax.set_ylabel(ylabel)
        ax.set_title(title)
        ax.grid(alpha=0.3)

        # phoneme strip: one box per interval; labels wider than their box cycle through three
        # text rows so that neighbours do not overprint each other
        row = 0
        for s, e, lab in intervals:
            p = _norm(lab)
            silent = p in (SIL, SP)
            bil = p in BILABIALS
            color = BILABIAL_COLOR if bil else (SILENCE_COLOR if silent else PHONE_COLOR)
            ph.axvspan(s, e, ymin=0.05, ymax=0.95, color=color, alpha=0.9 if bil else 1.0,
                       ec="white", lw=0.8)
            if silent:
                continue
            narrow = (e - s) / (t1 - t0) * width < 0.08 * len(p) + 0.06  # inches at font size 7
            y = (0.8, 0.5, 0.2)[row % 3] if narrow else 0.5
            row = row + 1 if narrow else 0
            ink = (BILABIAL_TEXT if narrow else "white") if bil else "black"
            ph.text((s + e) / 2, y, p, ha="center", va="center", fontsize=7 if narrow else 8,
                    color=ink, fontweight="bold" if bil else "normal")
        ph.set_yticks([])
        ph.set_ylim(0, 1)
        ph.set_xlim(t0, t1)
        ph.set_xlabel("time (s)")
        ph.legend(handles=[Patch(color=BILABIAL_COLOR, label="bilabial /p b m/"),
                           Patch(color=PHONE_COLOR, label="other phone"),
                           Patch(color=SILENCE_COLOR, label="silence")],
                  loc="upper center", bbox_to_anchor=(0.5, -0.75), ncol=3, fontsize=8, frameon=False)
        with atomic_path(out_png, suffix=".png") as tmp:
            fig.savefig(tmp, dpi=110, bbox_inches="tight", format="png")
    finally:
        plt.close(fig)


def _norm(label: str) -> str:
    """Upper case without stress digits; unknown labels are shown as given."""
    return "".join(c for c in str(label).upper() if not c.isdigit()).strip() or SIL
