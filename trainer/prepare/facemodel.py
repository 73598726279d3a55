"""The face model that replaces a 3DMM: metric-ish 3D landmarks from mediapipe, a rigid head pose per
frame (Kabsch on skull-rigid points), the neutral proxy mesh, expression residuals and a PCA basis,
and an eye-blink signal. Conventions (OpenCV camera, head coordinates in metres) in
docs/dataset-format.md."""

from __future__ import annotations

import numpy as np

from pdgs.trainer.prepare.topology import CHIN, EYE_OUTER, EYELIDS, FOREHEAD, N_MESH, NOMINAL_EYE_DISTANCE_M, RIGID_IDS
from pdgs.trainer.prepare.track import gaussian_smooth, smooth_rotations


def focal_for_fov(size: int, fov_deg: float) -> float:
    return 0.5 * size / np.tan(np.radians(fov_deg) / 2)


def lift_to_3d(lm: np.ndarray, f: float, c: float, depth_sigma: float) -> np.ndarray:
    """Camera-space points [T, 478, 3] (metres) from landmarks [T, 478, 3] (u, v, z in pixels).

    The face's depth comes from the outer-eye-corner distance (in 3D mediapipe units, so it does not
    shrink when the head turns) against a nominal 9 cm; each point then sits at that depth plus its own
    relative z, and is back-projected through its pixel, so it reprojects exactly onto the landmark."""
    eye = np.linalg.norm(lm[:, EYE_OUTER[0]] - lm[:, EYE_OUTER[1]], axis=1)  # [T] pixels
    z_face = gaussian_smooth(f * NOMINAL_EYE_DISTANCE_M / np.maximum(eye, 1e-3), depth_sigma)
    z = z_face[:, None] + lm[:, :, 2] * (z_face[:, None] / f)
    x = (lm[:, :, 0] - c) * z / f
    y = (lm[:, :, 1] - c) * z / f
    return np.stack([x, y, z], -1).astype(np.float64)


def kabsch(src: np.ndarray, dst: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """R [3,3], t [3] minimising |R src + t - dst|^2 over points [N, 3] (no scale)."""
    ms, md = src.mean(0), dst.mean(0)
    h = (src - ms).T @ (dst - md)
    u, _, vt = np.linalg.svd(h)
    d = np.sign(np.linalg.det(vt.T @ u.T))
    r = vt.T @ np.diag([1.0, 1.0, d]) @ u.T
    return r, md - r @ ms


def fit_poses(cam_pts: np.ndarray, neutral: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-frame head->camera pose (R [T,3,3], t [T,3]) aligning the neutral's rigid points."""
    rs, ts = [], []
    for p in cam_pts:
        r, t = kabsch(neutral[RIGID_IDS], p[RIGID_IDS])
        rs.append(r)
        ts.append(t)
    return np.array(rs), np.array(ts)


def to_head(cam_pts: np.ndarray, rs: np.ndarray, ts: np.ndarray) -> np.ndarray:
    """Head-coordinate points [T, 478, 3]: R^T (X - t)."""
    return np.einsum("tji,tnj->tni", rs, cam_pts - ts[:, None, :])


def canonical_frame(neutral: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Axes A [3,3] (rows x, y, z) and origin o [3] of head coordinates on a neutral shape: x from the
    subject's right outer eye corner to the left one, y from forehead towards chin (orthogonalised),
    z = x cross y (into the face), origin at the mean of the 468 mesh points."""
    x = neutral[EYE_OUTER[1]] - neutral[EYE_OUTER[0]]
    x /= np.linalg.norm(x)
    y = neutral[CHIN] - neutral[FOREHEAD]
    y -= x * (x @ y)
    y /= np.linalg.norm(y)
    return np.stack([x, y, np.cross(x, y)]), neutral[:N_MESH].mean(0)


def smooth_poses(rs: np.ndarray, ts: np.ndarray, sigma: float) -> tuple[np.ndarray, np.ndarray]:
    """Gaussian smoothing of rotations (as rotation vectors relative to the mean pose) and translations."""
    return smooth_rotations(rs, sigma), gaussian_smooth(ts, sigma)


def build_face_model(lm: np.ndarray, f: float, c: float, pose_sigma: float, n_basis: int,
                     rest_ids: np.ndarray | None = None) -> dict:
    """Everything of the face model from landmarks [T, 478, 3] (smoothed, gap-free).

    rest_ids: the frames of the speaker's rest face (`rest.rest_frames`); the neutral is their
    per-vertex median (None: all frames). Returns neutral [478,3], residuals [T,478,3] (head coords),
    head_pose [T,4,4] (head->camera), basis [K,478,3], weights [T,K], explained (variance share of
    the K components), rigid_rms (m)."""
    rest = np.arange(len(lm)) if rest_ids is None or len(rest_ids) == 0 else np.asarray(rest_ids)
    cam = lift_to_3d(lm, f, c, pose_sigma)
    neutral = cam[rest[0]] - cam[rest[0]][RIGID_IDS].mean(0)
    for _ in range(3):  # alternate pose and shape so the neutral is not biased to one frame
        rs, ts = fit_poses(cam, neutral)
        neutral = np.median(to_head(cam[rest], rs[rest], ts[rest]), axis=0)
    a, o = canonical_frame(neutral)
    neutral = (neutral - o) @ a.T
    rs, ts = fit_poses(cam, neutral)
    rs, ts = smooth_poses(rs, ts, pose_sigma)
    head = to_head(cam, rs, ts)
    neutral = np.median(head[rest], axis=0)  # the rest face: per-vertex median over the rest frames
    residuals = head - neutral
    rigid_rms = float(np.sqrt(np.mean(residuals[:, RIGID_IDS] ** 2)))
    flat = residuals.reshape(len(residuals), -1)
    # uncentred PCA: zero weights give back the neutral face. With fewer frames than coordinates the
    # eigenvectors come from the [T, T] Gram matrix (much cheaper than the 1434 x 1434 scatter matrix).
    t_frames, dim = flat.shape
    if n_basis <= t_frames < dim:
        evals, u = np.linalg.eigh(flat @ flat.T)
        evals, u = np.maximum(evals[::-1], 0.0), u[:, ::-1][:, :n_basis]
        basis = u.T @ flat / np.sqrt(np.maximum(evals[:n_basis], 1e-30))[:, None]
        basis = np.linalg.qr(basis.T)[0].T  # exactly orthonormal rows even where the rank is below K
    else:
        evals, evecs = np.linalg.eigh(flat.T @ flat)
        evals, basis = evals[::-1], evecs[:, ::-1][:, :n_basis].T  # [K, 1434] orthonormal rows
    order = np.arange(n_basis)
    weights = flat @ basis.T
    total = float(np.sum(evals)) or 1.0
    pose = np.tile(np.eye(4), (len(rs), 1, 1))
    pose[:, :3, :3] = rs
    pose[:, :3, 3] = ts
    return {
        "neutral": neutral.astype(np.float32), "residuals": residuals.astype(np.float32),
        "head_pose": pose, "basis": basis.reshape(-1, *neutral.shape).astype(np.float32),
        "weights": weights.astype(np.float32), "explained": float(np.sum(evals[order]) / total),
        "rigid_rms": rigid_rms,
    }


def eye_openness(head: np.ndarray) -> np.ndarray:
    """[T, 2] eyelid gap over eye width (subject's right, left) from head-coordinate points."""
    out = []
    for up, lo, a, b in EYELIDS:
        gap = np.linalg.norm(head[:, up] - head[:, lo], axis=1)
        width = np.linalg.norm(head[:, a] - head[:, b], axis=1)
        out.append(gap / np.maximum(width, 1e-9))
    return np.stack(out, 1).astype(np.float32)


def blink_signal(openness: np.ndarray) -> np.ndarray:
    """[T] in [0, 1]: 0 open, 1 closed. Each eye is normalised by its own 90th-percentile openness in
    this video; an eye at 40 % of that counts as fully closed."""
    open_ref = np.percentile(openness, 90, axis=0)
    b = np.clip((open_ref - openness) / (0.6 * np.maximum(open_ref, 1e-9)), 0.0, 1.0)
    return b.mean(1).astype(np.float32)


def project(points_head: np.ndarray, pose: np.ndarray, f: float, c: float) -> np.ndarray:
    """Pixels [..., N, 2] of head-coordinate points [..., N, 3] under head->camera pose [..., 4, 4]."""
    cam = np.einsum("...ij,...nj->...ni", pose[..., :3, :3], points_head) + pose[..., None, :3, 3]
    return f * cam[..., :2] / cam[..., 2:3] + c
