"""Face tracking: mediapipe face mesh (478 points) on every frame, gaps filled, and smoothed in time
without filling in short events: the head's motion and the slowly moving points are smoothed, the
lips and eyelids are kept as tracked (a lip closure or a blink can last a single frame)."""

from __future__ import annotations

import cv2
import numpy as np

from pdgs.errors import PdgsError
from pdgs.timebase import FPS


def gaussian_smooth(x: np.ndarray, sigma: float) -> np.ndarray:
    """Gaussian filter along axis 0 with edge replication (x: [T, ...])."""
    if sigma <= 0 or len(x) < 2:
        return x.copy()
    r = int(np.ceil(3 * sigma))
    k = np.exp(-0.5 * (np.arange(-r, r + 1) / sigma) ** 2)
    k /= k.sum()
    pad = np.concatenate([np.repeat(x[:1], r, 0), x, np.repeat(x[-1:], r, 0)], 0)
    out = np.zeros_like(x, dtype=np.float64)
    for i, w in enumerate(k):
        out += w * pad[i:i + len(x)]
    return out.astype(x.dtype)


def smooth_rotations(rs: np.ndarray, sigma: float) -> np.ndarray:
    """Gaussian smoothing of rotations [T, 3, 3] as rotation vectors relative to their mean rotation."""
    u, _, vt = np.linalg.svd(rs.mean(0))
    r_mean = u @ vt
    rv = np.array([cv2.Rodrigues(np.ascontiguousarray(r_mean.T @ r))[0][:, 0] for r in rs])
    rv = gaussian_smooth(rv, sigma)
    return np.array([r_mean @ cv2.Rodrigues(v.reshape(3, 1))[0] for v in rv])


def similarity(src: np.ndarray, dst: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """(s, R [3,3], t [3]) minimising |s R src + t - dst|^2 over points [N, 3] (Umeyama)."""
    ms, md = src.mean(0), dst.mean(0)
    a, b = src - ms, dst - md
    u, d, vt = np.linalg.svd(a.T @ b)
    e = np.diag([1.0, 1.0, np.sign(np.linalg.det(vt.T @ u.T))])
    r = vt.T @ e @ u.T
    s = float(np.sum(d * np.diag(e)) / max(np.sum(a * a), 1e-12))
    return s, r, md - s * r @ ms


def smooth_landmarks(lm: np.ndarray, sigma: float, rigid_ids: np.ndarray, sharp_ids: np.ndarray,
                     block: int = 48) -> np.ndarray:
    """Temporal smoothing [T, N, 3] -> [T, N, 3] that keeps short closures.

    Each frame is split into a similarity pose (scale, rotation, translation fitted on `rigid_ids`
    against the track's median shape) and its shape in that pose's frame. The pose is smoothed with
    a Gaussian of `sigma` frames (log scale, rotation vector, translation), so is the shape of every
    point except `sharp_ids` (lips, eyelids), whose shape is kept frame by frame; the frames are then
    recomposed. A static head's lips are therefore exactly the tracked ones, and a one-frame closure
    stays closed; only the head's jitter and the slow points are filtered.

    Memory: the points are done `block` at a time (every step after the pose is per point), so the
    float64 work arrays are [T, block, 3], not [T, N, 3]: flat in N and a small share of T x N."""
    if sigma <= 0 or len(lm) < 2:
        return lm.copy()
    rigid = np.asarray(lm[:, rigid_ids], np.float64)
    ref = np.median(rigid, axis=0)
    poses = [similarity(ref, f) for f in rigid]
    s = np.array([p[0] for p in poses])
    rs = np.array([p[1] for p in poses])
    ts = np.array([p[2] for p in poses])
    s2 = np.exp(gaussian_smooth(np.log(s), sigma))
    rs2 = smooth_rotations(rs, sigma)
    ts2 = gaussian_smooth(ts, sigma)
    sharp = np.zeros(lm.shape[1], bool)
    sharp[np.asarray(sharp_ids)] = True
    out = np.empty_like(lm)
    for a in range(0, lm.shape[1], block):
        x = np.asarray(lm[:, a:a + block], np.float64)
        local = np.einsum("tji,tnj->tni", rs, x - ts[:, None]) / s[:, None, None]  # R^T (X - t) / s
        smooth = gaussian_smooth(local, sigma)
        keep = sharp[a:a + block]
        smooth[:, keep] = local[:, keep]
        out[:, a:a + block] = s2[:, None, None] * np.einsum("tij,tnj->tni", rs2, smooth) + ts2[:, None]
    return out


def runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """Inclusive (first, last) index ranges where mask is True."""
    out, start = [], None
    for i, m in enumerate(mask):
        if m and start is None:
            start = i
        elif not m and start is not None:
            out.append((start, i - 1))
            start = None
    if start is not None:
        out.append((start, len(mask) - 1))
    return out


def fill_gaps(landmarks: np.ndarray, detected: np.ndarray, max_gap: int) -> list[tuple[int, int]]:
    """Interpolate missing frames in place (linear between neighbours, held at the ends).

    Raises PdgsError naming every run of missing frames longer than max_gap. Returns the filled runs."""
    missing = ~detected
    gaps = runs(missing)
    if not detected.any():
        raise PdgsError(f"no face found in any frame (frames 0-{len(detected) - 1})")
    long = [g for g in gaps if g[1] - g[0] + 1 > max_gap]
    if long:
        ranges = ", ".join(f"{a}-{b}" for a, b in long)
        raise PdgsError(f"no face in frames {ranges} (runs longer than {max_gap} frames at {FPS} fps;"
                        f" trim the video or raise --max-gap)")
    idx = np.nonzero(detected)[0]
    flat = landmarks.reshape(len(landmarks), -1)
    for a, b in gaps:
        lo = idx[idx < a]
        hi = idx[idx > b]
        for t in range(a, b + 1):
            if len(lo) and len(hi):
                w = (t - lo[-1]) / (hi[0] - lo[-1])
                flat[t] = (1 - w) * flat[lo[-1]] + w * flat[hi[0]]
            else:
                flat[t] = flat[lo[-1]] if len(lo) else flat[hi[0]]
    return gaps


class FaceTracker:
    """Video-mode face mesh; `track(rgb) -> [478, 3] or None` in pixels (u, v) and z in pixels.

    u = x_norm * S - 0.5 puts mediapipe's normalised coordinates (0 at the image's left edge) into the
    OpenCV convention where pixel i is centred at i. z is mediapipe's relative depth times S."""

    def __init__(self):
        import mediapipe as mp
        self._mesh = mp.solutions.face_mesh.FaceMesh(static_image_mode=False, max_num_faces=1,
                                                     refine_landmarks=True, min_detection_confidence=0.5,
                                                     min_tracking_confidence=0.5)
        self._detector = mp.solutions.face_detection.FaceDetection(model_selection=1,
                                                                   min_detection_confidence=0.6)

    def track(self, rgb: np.ndarray) -> np.ndarray | None:
        res = self._mesh.process(rgb)
        if not res.multi_face_landmarks:
            return None
        h, w = rgb.shape[:2]
        lm = res.multi_face_landmarks[0].landmark
        a = np.array([(p.x, p.y, p.z) for p in lm], np.float32)
        return np.stack([a[:, 0] * w - 0.5, a[:, 1] * h - 0.5, a[:, 2] * w], 1)

    def count_faces(self, rgb: np.ndarray) -> int:
        res = self._detector.process(rgb)
        return len(res.detections or [])

    def close(self):
        self._mesh.close()
        self._detector.close()
