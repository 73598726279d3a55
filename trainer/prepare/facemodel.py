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


def face_depth(lm: np.ndarray, f: float, depth_sigma: float) -> np.ndarray:
    """The face's camera depth [T] (metres) from the outer-eye-corner distance (in 3D mediapipe
    units, so it does not shrink when the head turns) against a nominal 9 cm, smoothed in time."""
    eye = np.linalg.norm(np.asarray(lm[:, EYE_OUTER[0]], np.float64) - lm[:, EYE_OUTER[1]], axis=1)  # [T] px
    return gaussian_smooth(f * NOMINAL_EYE_DISTANCE_M / np.maximum(eye, 1e-3), depth_sigma)


def back_project(lm: np.ndarray, z_face: np.ndarray, f: float, c: float) -> np.ndarray:
    """Camera-space points [T, n, 3] (metres, float64) of landmarks [T, n, 3] (u, v, z in pixels):
    each point sits at the face's depth plus its own relative z and is back-projected through its
    pixel, so it reprojects exactly onto the landmark."""
    lm = np.asarray(lm, np.float64)
    z = z_face[:, None] + lm[:, :, 2] * (z_face[:, None] / f)
    return np.stack([(lm[:, :, 0] - c) * z / f, (lm[:, :, 1] - c) * z / f, z], -1)


def kabsch(src: np.ndarray, dst: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """R [3,3], t [3] minimising |R src + t - dst|^2 over points [N, 3] (no scale)."""
    ms, md = src.mean(0), dst.mean(0)
    h = (src - ms).T @ (dst - md)
    u, _, vt = np.linalg.svd(h)
    d = np.sign(np.linalg.det(vt.T @ u.T))
    r = vt.T @ np.diag([1.0, 1.0, d]) @ u.T
    return r, md - r @ ms


def fit_poses(cam_rigid: np.ndarray, neutral_rigid: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-frame head->camera pose (R [T,3,3], t [T,3]) aligning the neutral's rigid points
    [R, 3] to the camera-space rigid points [T, R, 3]."""
    rs, ts = [], []
    for p in cam_rigid:
        r, t = kabsch(neutral_rigid, p)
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


VERTEX_BLOCK = 48  # points per block of the per-point passes (memory: [T, block, 3] float64)
FRAME_BLOCK = 1024  # frames per block of the PCA passes


def _blocks(n: int, size: int):
    return (slice(a, min(n, a + size)) for a in range(0, n, size))


def build_face_model(lm: np.ndarray, f: float, c: float, pose_sigma: float, n_basis: int,
                     rest_ids: np.ndarray | None = None) -> dict:
    """Everything of the face model from landmarks [T, 478, 3] (smoothed, gap-free; any float dtype,
    a memory map will do).

    rest_ids: the frames of the speaker's rest face (`rest.rest_frames`); the neutral is their
    per-vertex median (None: all frames). Returns neutral [478,3], residuals [T,478,3] (head coords),
    head_pose [T,4,4] (head->camera), basis [K,478,3], weights [T,K], explained (variance share of
    the K components), rigid_rms (m).

    Memory: apart from the float32 residuals, the work is done in blocks of points (poses, medians,
    residuals) or of frames (PCA), so a long video needs little more than its residuals."""
    t_frames, n_pts = lm.shape[:2]
    rest = np.arange(t_frames) if rest_ids is None or len(rest_ids) == 0 else np.asarray(rest_ids)
    z_face = face_depth(lm, f, pose_sigma)

    def cam(frames, pts):  # camera-space points [len(frames), n, 3] of some frames and points
        return back_project(lm[:, pts][frames], z_face[frames], f, c)

    def median_head(rs, ts):  # per-point median of the rest frames in head coordinates [N, 3]
        out = np.empty((n_pts, 3))
        for pts in _blocks(n_pts, VERTEX_BLOCK):
            out[pts] = np.median(to_head(cam(rest, pts), rs[rest], ts[rest]), axis=0)
        return out

    cam_rigid = cam(slice(None), RIGID_IDS)
    neutral = cam(rest[:1], slice(None))[0]
    neutral = neutral - neutral[RIGID_IDS].mean(0)
    for _ in range(3):  # alternate pose and shape so the neutral is not biased to one frame
        rs, ts = fit_poses(cam_rigid, neutral[RIGID_IDS])
        neutral = median_head(rs, ts)
    a, o = canonical_frame(neutral)
    neutral = (neutral - o) @ a.T
    rs, ts = fit_poses(cam_rigid, neutral[RIGID_IDS])
    rs, ts = smooth_poses(rs, ts, pose_sigma)
    neutral = median_head(rs, ts)  # the rest face: per-vertex median over the rest frames
    residuals = np.empty((t_frames, n_pts, 3), np.float32)
    rigid_sq = 0.0
    rigid = np.zeros(n_pts, bool)
    rigid[RIGID_IDS] = True
    for pts in _blocks(n_pts, VERTEX_BLOCK):
        res = to_head(cam(slice(None), pts), rs, ts) - neutral[pts]
        rigid_sq += float(np.sum(res[:, rigid[pts]] ** 2))
        residuals[:, pts] = res
    rigid_rms = float(np.sqrt(rigid_sq / (t_frames * len(RIGID_IDS) * 3)))
    flat = residuals.reshape(t_frames, -1)
    dim = flat.shape[1]
    # uncentred PCA: zero weights give back the neutral face. With fewer frames than coordinates the
    # eigenvectors come from the [T, T] Gram matrix (much cheaper than the 1434 x 1434 scatter matrix).
    if n_basis <= t_frames < dim:
        flat64 = flat.astype(np.float64)
        evals, u = np.linalg.eigh(flat64 @ flat64.T)
        evals, u = np.maximum(evals[::-1], 0.0), u[:, ::-1][:, :n_basis]
        basis = u.T @ flat64 / np.sqrt(np.maximum(evals[:n_basis], 1e-30))[:, None]
        basis = np.linalg.qr(basis.T)[0].T  # exactly orthonormal rows even where the rank is below K
    else:
        scatter = np.zeros((dim, dim))
        for fr in _blocks(t_frames, FRAME_BLOCK):
            chunk = flat[fr].astype(np.float64)
            scatter += chunk.T @ chunk
        evals, evecs = np.linalg.eigh(scatter)
        evals, basis = evals[::-1], evecs[:, ::-1][:, :n_basis].T  # [K, 1434] orthonormal rows
    weights = np.concatenate([flat[fr].astype(np.float64) @ basis.T for fr in _blocks(t_frames, FRAME_BLOCK)])
    total = float(np.sum(evals)) or 1.0
    pose = np.tile(np.eye(4), (len(rs), 1, 1))
    pose[:, :3, :3] = rs
    pose[:, :3, 3] = ts
    return {
        "neutral": neutral.astype(np.float32), "residuals": residuals,
        "head_pose": pose, "basis": basis.reshape(-1, *neutral.shape).astype(np.float32),
        "weights": weights.astype(np.float32), "explained": float(np.sum(evals[:n_basis]) / total),
        "rigid_rms": rigid_rms,
    }


def eye_openness(head: np.ndarray, residuals: np.ndarray | None = None) -> np.ndarray:
    """[T, 2] eyelid gap over eye width (subject's right, left) from head-coordinate points
    [T, 478, 3], or from the neutral [478, 3] and residuals [T, 478, 3] (then only the eye points
    are added up: no [T, 478, 3] copy)."""
    def pt(i):
        return head[:, i] if residuals is None else head[i] + residuals[:, i]

    out = []
    for up, lo, a, b in EYELIDS:
        gap = np.linalg.norm(pt(up) - pt(lo), axis=1)
        width = np.linalg.norm(pt(a) - pt(b), axis=1)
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


def reprojection_errors(lm: np.ndarray, pose: np.ndarray, f: float, c: float, points_of,
                        block: int = FRAME_BLOCK) -> np.ndarray:
    """Pixel distance [T, N] (float32) between landmarks [T, N, 2|3] and head-coordinate points
    projected with their frame's pose; `points_of(frames)` gives the points [n, N, 3] of a slice of
    frames, so only a block of frames is ever in float64."""
    out = np.empty(lm.shape[:2], np.float32)
    for fr in _blocks(len(lm), block):
        proj = project(np.asarray(points_of(fr), np.float64), pose[fr], f, c)
        out[fr] = np.linalg.norm(proj - lm[fr, :, :2], axis=-1)
    return out
