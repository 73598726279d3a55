"""The test split's face-crop PSNR frame by frame: where the image error comes from, and how much of
it the motion model adds to the Gaussians' own (the same frames rendered with the dataset's tracked
deformation). Writes psnr.png (both tracks over time above the phone strip) and psnr_frames.json,
and names the half second where the motion model loses most against the tracked deformation
(docs/metrics.md "Face PSNR per frame").

Shapes: frames, real [T, R, R, 3] uint8; per-frame tracks [T] dB; frame ids [T] dataset indices.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from pdgs.atomic import atomic_write_text
from pdgs.eval.metrics import image
from pdgs.eval.metrics.gate_plot import plot_over_phones
from pdgs.eval.metrics.lmd_track import WINDOW_SECONDS, track_section, worst_note

PNG, JSON = "psnr.png", "psnr_frames.json"
FORMAT_VERSION = 1
MODEL, TRACKED = "motion model", "tracked deformation"


def face_psnr_frames(frames: np.ndarray, real: np.ndarray, box: tuple[int, int, int, int]) -> np.ndarray:
    """[T] float64: the PSNR (dB) of each frame's face crop `box` (image.face_crop_box) against the
    real frame's; identical crops give inf."""
    if len(frames) != len(real):
        raise ValueError(f"{len(frames)} frames against {len(real)} real ones")
    return np.array([image.psnr(image.crop(a, box), image.crop(b, box)) for a, b in zip(frames, real, strict=True)],
                    np.float64)


def motion_loss_note(model_db: np.ndarray, tracked_db: np.ndarray, intervals: list[tuple[float, float, str]],
                     fps: float, first_frame: int = 0):
    """`lmd_track.worst_note` of the per-frame loss tracked - model [T] (dB, inf-free): the
    WINDOW_SECONDS where the motion model's frames fall furthest under the tracked deformation's."""
    loss = np.asarray(tracked_db, np.float64) - np.asarray(model_db, np.float64)
    loss[~np.isfinite(loss)] = np.nan
    return worst_note(loss, intervals, fps, first_frame, unit="dB")


def write_psnr_track(out_dir: str | os.PathLike, frame_ids: np.ndarray, model_db: np.ndarray,
                     tracked_db: np.ndarray | None, intervals: list[tuple[float, float, str]], fps: float) -> None:
    """out_dir/psnr.png and out_dir/psnr_frames.json (both atomic) for the face-crop PSNR per frame
    [T] of the motion model's render and, where the dataset's mesh is the bundle's, of the tracked
    deformation's (else None) at the dataset frames frame_ids [T]; intervals in seconds from
    frame_ids[0]. The JSON (format 1): {"format_version", "fps", "frames": [T] dataset indices,
    "face_psnr_db": {"motion model": [T], "tracked deformation": [T] (absent without it)} (null: an
    identical crop), "motion_loss_worst_window": `motion_loss_note` or null}."""
    ids = np.asarray(frame_ids).reshape(-1)
    tracks = {MODEL: np.asarray(model_db, np.float64).reshape(-1)}
    if tracked_db is not None:
        tracks[TRACKED] = np.asarray(tracked_db, np.float64).reshape(-1)
    if any(len(v) != len(ids) for v in tracks.values()):
        raise ValueError(f"{len(ids)} frames against tracks of {[len(v) for v in tracks.values()]}")
    out = Path(out_dir)
    shown = {k: np.where(np.isfinite(v), v, np.nan) for k, v in tracks.items()}
    plot_over_phones((np.arange(len(ids)) + 0.5) / fps, shown, intervals, out / PNG,
                     "Face crop PSNR per test frame", "PSNR (dB)", from_zero=False)
    note = (motion_loss_note(tracks[MODEL], tracks[TRACKED], intervals, fps, int(ids[0]))
            if TRACKED in tracks else None)
    doc = {"format_version": FORMAT_VERSION, "fps": fps, "frames": [int(t) for t in ids],
           "face_psnr_db": {k: [round(float(x), 3) if np.isfinite(x) else None for x in v] for k, v in tracks.items()},
           "motion_loss_worst_window": note if isinstance(note, str) else None}
    atomic_write_text(out / JSON, json.dumps(doc) + "\n")


def read_psnr_track(path: str | os.PathLike) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """psnr_frames.json -> (frame ids [T], track name -> face PSNR [T] dB, inf for an identical crop)."""
    doc = json.loads(Path(path).read_text())
    if doc.get("format_version") != FORMAT_VERSION:
        raise ValueError(f"{path}: psnr_frames format {doc.get('format_version')!r}, expected {FORMAT_VERSION}")
    return (np.asarray(doc["frames"], np.int64),
            {k: np.array([np.inf if x is None else x for x in v], np.float64) for k, v in doc["face_psnr_db"].items()})


def report_lines(out_dir: str | os.PathLike) -> list[str]:
    """report.md's section on the face PSNR per frame from out_dir's psnr_frames.json (none: no lines)."""
    def bullets(doc: dict) -> list[str]:
        note = doc.get("motion_loss_worst_window")
        return ([f"- the {WINDOW_SECONDS:g} s where the motion model loses most against the tracked "
                 f"deformation: {note}"] if note else [])

    return track_section(out_dir, JSON, PNG, "Face PSNR per frame",
                         f"The face crop's PSNR on each test frame ({JSON}), the motion model's render and the "
                         "tracked deformation's (docs/metrics.md \"Face PSNR per frame\").", bullets)
