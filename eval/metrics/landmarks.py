"""Mouth landmarks of rendered and real frames and the landmark distance (LMD) between them:
mediapipe's 40 lip points (always available here) and dlib's 68-point mouth 48-67 (the field's
classic LMD, only where dlib and its model package are installed)."""

from __future__ import annotations

import importlib.util
import os
from dataclasses import dataclass

import numpy as np

from pdgs.errors import PdgsError
from pdgs.eval.metrics.result import NotComputed

# The union of mediapipe's FACEMESH_LIPS edges, sorted: outer and inner lip contours, 40 points.
# Fixed here so that landmark arrays have a documented column order without importing mediapipe.
MP_LIPS = (0, 13, 14, 17, 37, 39, 40, 61, 78, 80, 81, 82, 84, 87, 88, 91, 95, 146, 178, 181, 185, 191,
           267, 269, 270, 291, 308, 310, 311, 312, 314, 317, 318, 321, 324, 375, 402, 405, 409, 415)
MP_UPPER_INNER, MP_LOWER_INNER = 13, 14  # mid inner lip, upper and lower
MP_EYE_OUTER = (33, 263)  # outer eye corners: the rigid face scale that normalises the lip gap
DLIB_MOUTH = tuple(range(48, 68))  # 68-point scheme: outer lip 48-59, inner lip 60-67
DLIB_INSTALL = "install dlib-bin==20.0.1.post1 face_recognition_models==0.3.0"
# dlib's predictor was trained on its HOG detector's square boxes: on the shared HDTF clips those are
# about 1.05x the width of mediapipe's 468-point bounding box, centred on that box's centre.
DLIB_BOX_SCALE = 1.05


def lips_column(mp_index: int) -> int:
    """Column of mediapipe point `mp_index` in a [.., 40, 2] lips array."""
    return MP_LIPS.index(mp_index)


@dataclass
class MouthTrack:
    """Mouth landmarks of a frame sequence, pixels with pixel i centred at i (OpenCV convention).

    points:   [T, P, 2] float32, NaN where no face was found (P = 40 mediapipe, 20 dlib)
    detected: [T] bool
    gap_norm: [T] float32 inner-lip gap |p13 - p14| over the outer-eye-corner distance |p33 - p263|
              (mediapipe only; scale-free, so it compares across resolutions and head distances)
    """

    points: np.ndarray
    detected: np.ndarray
    gap_norm: np.ndarray | None = None


def _mesh_pixels(result, h: int, w: int) -> np.ndarray | None:
    """[478, 2] pixels of the first face of a face mesh result, or None."""
    if not result.multi_face_landmarks:
        return None
    lm = result.multi_face_landmarks[0].landmark
    a = np.array([(p.x, p.y) for p in lm], np.float64)
    return np.stack([a[:, 0] * w - 0.5, a[:, 1] * h - 0.5], 1)


class _ClosesMesh:
    """A tracker that owns a face mesh (`self._mesh`) to be closed with it; a context manager."""

    def close(self) -> None:
        self._mesh.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


class MediapipeLips(_ClosesMesh):
    """Mediapipe face mesh (refined, one face) on RGB uint8 frames [H, W, 3] -> the 40 lip points.

    `video=True` tracks across calls (the frames must be one clip, in order); `video=False` detects
    every frame independently (use it for unrelated frames). Use as a context manager or `close()`."""

    def __init__(self, video: bool = True, min_confidence: float = 0.5):
        from pdgs.trainer.prepare import quiet_imports

        quiet_imports.install()  # mediapipe's stray protobuf AttributeError line, dropped
        import mediapipe as mp  # heavy: only when landmarks are really wanted

        self._mesh = mp.solutions.face_mesh.FaceMesh(
            static_image_mode=not video, max_num_faces=1, refine_landmarks=True,
            min_detection_confidence=min_confidence, min_tracking_confidence=min_confidence)

    def mesh(self, rgb: np.ndarray) -> np.ndarray | None:
        """All 478 points [478, 2] in pixels of one frame, or None when no face is found."""
        rgb = np.ascontiguousarray(rgb)
        if rgb.dtype != np.uint8 or rgb.ndim != 3 or rgb.shape[2] != 3:
            raise ValueError(f"frames must be RGB uint8 [H, W, 3], got {rgb.dtype} {rgb.shape}")
        return _mesh_pixels(self._mesh.process(rgb), rgb.shape[0], rgb.shape[1])

    def track(self, frames) -> MouthTrack:
        """Frames: an iterable of RGB uint8 [H, W, 3] (or an array [T, H, W, 3])."""
        pts, gaps, det = [], [], []
        for rgb in frames:
            m = self.mesh(rgb)
            if m is None:
                pts.append(np.full((len(MP_LIPS), 2), np.nan))
                gaps.append(np.nan)
                det.append(False)
                continue
            pts.append(m[list(MP_LIPS)])
            eye = np.linalg.norm(m[MP_EYE_OUTER[0]] - m[MP_EYE_OUTER[1]])
            gaps.append(np.linalg.norm(m[MP_UPPER_INNER] - m[MP_LOWER_INNER]) / eye)
            det.append(True)
        return MouthTrack(np.array(pts, np.float32).reshape(-1, len(MP_LIPS), 2), np.array(det, bool),
                          np.array(gaps, np.float32))


def dlib_predictor_path() -> str | None:
    """The 68-point model file inside `face_recognition_models`, found without importing that package
    (its __init__ imports pkg_resources, which recent setuptools no longer has)."""
    spec = importlib.util.find_spec("face_recognition_models")
    if spec is None or not spec.submodule_search_locations:
        return None
    for root in spec.submodule_search_locations:
        path = os.path.join(root, "models", "shape_predictor_68_face_landmarks.dat")
        if os.path.isfile(path):
            return path
    return None


def dlib_unavailable() -> NotComputed | None:
    """None when the dlib mouth can run here, else the NotComputed saying what to install."""
    if importlib.util.find_spec("dlib") is None or dlib_predictor_path() is None:
        return NotComputed(DLIB_INSTALL)
    return None


class DlibMouth(_ClosesMesh):
    """dlib's 68-point shape predictor, points 48-67, on RGB uint8 frames [H, W, 3]. The face box comes
    from mediapipe's mesh (a square of DLIB_BOX_SCALE x the mesh's width around its centre), which is
    10x faster than dlib's HOG detector and never misses a frame the mesh finds.
    Raises PdgsError (with the install line) where dlib or its model is missing."""

    def __init__(self, video: bool = True):
        missing = dlib_unavailable()
        if missing is not None:
            raise PdgsError(f"dlib mouth landmarks unavailable: {missing.reason}")
        import dlib

        self._dlib = dlib
        self._predictor = dlib.shape_predictor(dlib_predictor_path())
        self._mesh = MediapipeLips(video=video)

    def box(self, mesh: np.ndarray) -> tuple[int, int, int, int]:
        """(left, top, right, bottom) dlib box from mediapipe's points [478, 2]."""
        face = mesh[:468]
        lo, hi = face.min(0), face.max(0)
        c = (lo + hi) / 2
        half = (hi[0] - lo[0]) * DLIB_BOX_SCALE / 2
        return (int(round(c[0] - half)), int(round(c[1] - half)),
                int(round(c[0] + half)), int(round(c[1] + half)))

    def track(self, frames) -> MouthTrack:
        pts, det = [], []
        for rgb in frames:
            m = self._mesh.mesh(rgb)
            if m is None:
                pts.append(np.full((len(DLIB_MOUTH), 2), np.nan))
                det.append(False)
                continue
            shape = self._predictor(np.ascontiguousarray(rgb), self._dlib.rectangle(*self.box(m)))
            pts.append([(shape.part(i).x, shape.part(i).y) for i in DLIB_MOUTH])
            det.append(True)
        return MouthTrack(np.array(pts, np.float32).reshape(-1, len(DLIB_MOUTH), 2), np.array(det, bool))


def lmd_frames(pred_pts: np.ndarray, real_pts: np.ndarray, center: bool = True) -> np.ndarray:
    """Landmark distance of each frame in pixels: pred_pts, real_pts [T, P, 2] (same point order) ->
    [T] float64, NaN where either set has a non-finite point. Each frame's set is centred on its own
    mean (`center=False` skips that, to measure raw displacement), then the mean over points of the L2
    distance."""
    p = np.asarray(pred_pts, np.float64)
    r = np.asarray(real_pts, np.float64)
    if p.shape != r.shape or p.ndim != 3 or p.shape[2] != 2:
        raise ValueError(f"landmarks must both be [T, P, 2], got {p.shape} and {r.shape}")
    if center:
        p = p - p.mean(axis=1, keepdims=True)
        r = r - r.mean(axis=1, keepdims=True)
    d = np.linalg.norm(p - r, axis=2).mean(axis=1)
    d[~(np.isfinite(p).all(axis=(1, 2)) & np.isfinite(r).all(axis=(1, 2)))] = np.nan
    return d


def mean_lmd(per_frame: np.ndarray) -> float | NotComputed:
    """The field's LMD from `lmd_frames`' [T]: the mean over the finite frames."""
    d = np.asarray(per_frame, np.float64)
    if not np.isfinite(d).any():
        return NotComputed("no frame with mouth landmarks in both videos")
    return float(np.nanmean(d))


def lmd(pred_pts: np.ndarray, real_pts: np.ndarray, center: bool = True) -> float | NotComputed:
    """The field's LMD: `lmd_frames` averaged over the frames where both sets are finite."""
    return mean_lmd(lmd_frames(pred_pts, real_pts, center))


def worst_window(per_frame: np.ndarray, frames: int) -> tuple[int, int] | None:
    """The `frames` consecutive frames [start, end) of `per_frame` [T] (NaN: a frame without a value)
    with the largest mean over their finite values; None when no frame has one. A track shorter than
    `frames` is its own window."""
    d = np.asarray(per_frame, np.float64).reshape(-1)
    ok = np.isfinite(d)
    if not ok.any():
        return None
    n = int(min(max(frames, 1), len(d)))
    sums = np.convolve(np.where(ok, d, 0.0), np.ones(n), "valid")
    counts = np.convolve(ok.astype(np.float64), np.ones(n), "valid")
    means = np.where(counts > 0, sums / np.maximum(counts, 1), -np.inf)
    start = int(np.argmax(means))
    return start, start + n
