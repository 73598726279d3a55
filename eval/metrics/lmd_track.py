"""The test split's landmark distance frame by frame: where the LMD comes from. Writes lmd.png (the
dlib and mediapipe distances over time above the phone strip) and lmd_frames.json, and names the
worst half second with its phones (docs/metrics.md "LMD per frame")."""

from __future__ import annotations

import json
import os
from collections.abc import Callable
from pathlib import Path

import numpy as np

from pdgs.atomic import atomic_write_text
from pdgs.eval.metrics.closure import window_intervals
from pdgs.eval.metrics.gate_plot import plot_over_phones
from pdgs.eval.metrics.landmarks import worst_window
from pdgs.eval.metrics.result import NotComputed

WINDOW_SECONDS = 0.5
PNG, JSON = "lmd.png", "lmd_frames.json"
FORMAT_VERSION = 1


def window_phones(intervals: list[tuple[float, float, str]], start_s: float, end_s: float) -> list[str]:
    """The labels of the intervals overlapping [start_s, end_s), in time order, a repeated label once."""
    out: list[str] = []
    for _, _, lab in window_intervals(sorted(intervals), start_s, end_s):
        if not out or out[-1] != lab:
            out.append(lab)
    return out


def worst_note(per_frame: np.ndarray, intervals: list[tuple[float, float, str]], fps: float,
               first_frame: int = 0, unit: str = "px") -> str | NotComputed:
    """'frames A-B (S-E s: PHONES): X px, the other frames Y px' for the worst WINDOW_SECONDS of
    per_frame [T] (the highest mean; NaN: no value). Frames are numbered from `first_frame` (the
    dataset's index of per_frame[0]); times and `intervals` are seconds from per_frame[0]'s start;
    `unit` follows each value."""
    d = np.asarray(per_frame, np.float64).reshape(-1)
    win = worst_window(d, int(round(WINDOW_SECONDS * fps)))
    if win is None:
        return NotComputed("no frame with a value")
    a, b = win
    inside, rest = d[a:b], np.concatenate([d[:a], d[b:]])
    other = f"{np.nanmean(rest):.2f} {unit}" if np.isfinite(rest).any() else "none"
    phones = " ".join(window_phones(intervals, a / fps, b / fps)) or "-"
    return (f"frames {first_frame + a}-{first_frame + b - 1} ({a / fps:.2f}-{b / fps:.2f} s: {phones}): "
            f"{np.nanmean(inside):.2f} {unit}, the other frames {other}")


def write_lmd_track(out_dir: str | os.PathLike, frame_ids: np.ndarray, tracks: dict[str, np.ndarray],
                    intervals: list[tuple[float, float, str]], fps: float) -> None:
    """out_dir/lmd.png and out_dir/lmd_frames.json (both atomic) for tracks: name -> per-frame LMD [T]
    (NaN: no landmarks) at the dataset frames frame_ids [T]; intervals in seconds from frame_ids[0].
    The JSON (format 1): {"format_version", "fps", "frames": [T] dataset indices, "lmd_px": {name: [T]
    px or null}, "worst_window": {name: `worst_note` or null}}."""
    ids = np.asarray(frame_ids).reshape(-1)
    out = Path(out_dir)
    plot_over_phones((np.arange(len(ids)) + 0.5) / fps, tracks, intervals, out / PNG,
                     "Mouth landmark distance per test frame", "LMD (px)")
    worst = {k: worst_note(v, intervals, fps, int(ids[0])) for k, v in tracks.items()}
    doc = {"format_version": FORMAT_VERSION, "fps": fps, "frames": [int(t) for t in ids],
           "lmd_px": {k: [None if not np.isfinite(x) else round(float(x), 4) for x in np.asarray(v).reshape(-1)]
                      for k, v in tracks.items()},
           "worst_window": {k: v if isinstance(v, str) else None for k, v in worst.items()}}
    atomic_write_text(out / JSON, json.dumps(doc) + "\n")


def read_lmd_track(path: str | os.PathLike) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """lmd_frames.json -> (frame ids [T], name -> per-frame LMD [T] with NaN for no landmarks)."""
    doc = json.loads(Path(path).read_text())
    if doc.get("format_version") != FORMAT_VERSION:
        raise ValueError(f"{path}: lmd_frames format {doc.get('format_version')!r}, expected {FORMAT_VERSION}")
    return (np.asarray(doc["frames"], np.int64),
            {k: np.array([np.nan if x is None else x for x in v], np.float64) for k, v in doc["lmd_px"].items()})


def track_section(out_dir: str | os.PathLike, json_name: str, png_name: str, heading: str, intro: str,
                  bullets: Callable[[dict], list[str]]) -> list[str]:
    """report.md's section on one per-frame track (this one, psnr_track's): "## heading", `intro`,
    the lines `bullets` makes of out_dir/json_name's document (each followed by a blank line when
    there are any) and the plot out_dir/png_name; no lines when either file is missing."""
    path = Path(out_dir) / json_name
    if not path.is_file() or not (Path(out_dir) / png_name).is_file():
        return []
    items = bullets(json.loads(path.read_text()))
    return ["", f"## {heading}", "", intro, "", *items, *([""] if items else []), f"![{png_name}]({png_name})"]


def report_lines(out_dir: str | os.PathLike) -> list[str]:
    """report.md's section on the LMD per frame from out_dir's lmd_frames.json (none there: no lines)."""
    return track_section(out_dir, JSON, PNG, "LMD per frame",
                         f"The mouth landmark distance of each test frame ({JSON}); the worst "
                         f"{WINDOW_SECONDS:g} s of each (docs/metrics.md \"LMD per frame\"):",
                         lambda doc: [f"- {name}: {note}" for name, note in doc.get("worst_window", {}).items()
                                      if note])
