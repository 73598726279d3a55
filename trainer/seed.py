"""The initial avatar: Gaussians on the proxy mesh's triangles and inside the mouth (bound to the
mesh), random ones around the head (rigid), and over the torso and neck (static).

The head/torso boundary is chosen, not learned: in the seeding frame, person-mask pixels below
the chin line become static Gaussians in camera space; everything above follows the head.
"""

from __future__ import annotations

import numpy as np
import torch

from pdgs.gaussians import rgb_to_sh_dc, sh_coeff_count
from pdgs.groups import FACE, RIGID, STATIC
from pdgs.trainer.avatar import Avatar
from pdgs.trainer.config import SeedConfig

# mediapipe's inner-lip ring (upper lip left to right, then lower lip right to left).
INNER_LIP = (78, 191, 80, 81, 82, 13, 312, 311, 310, 415, 308, 324, 318, 402, 317, 14, 87, 178, 88, 95)
# the outer lip contour and mouth corners (mediapipe FACEMESH_LIPS without the inner ring)
LIP_POINTS = (0, 17, 37, 39, 40, 61, 84, 91, 146, 181, 185, 267, 269, 270, 291, 314, 321, 375, 405, 409)
CHIN = 152
UPPER_INNER_LIP = INNER_LIP[:11]  # 78 ... 308 along the upper lip (the corners are in both)
LIP_CORNERS = (INNER_LIP[0], INNER_LIP[10])  # 78, 308


def _project(points_cam: np.ndarray, fx, fy, cx, cy) -> np.ndarray:
    z = np.maximum(points_cam[:, 2], 1e-6)
    return np.stack([fx * points_cam[:, 0] / z + cx, fy * points_cam[:, 1] / z + cy], 1)


def _sample_colours(image: np.ndarray, uv: np.ndarray) -> np.ndarray:
    h, w = image.shape[:2]
    x = np.clip(np.rint(uv[:, 0]).astype(int), 0, w - 1)
    y = np.clip(np.rint(uv[:, 1]).astype(int), 0, h - 1)
    return image[y, x].astype(np.float32) / 255.0


def _barycentric(rng: np.random.Generator, n: int) -> np.ndarray:
    """[n, 3] uniform barycentric samples on a triangle."""
    r1, r2 = rng.random(n), rng.random(n)
    s = np.sqrt(r1)
    return np.stack([1 - s, s * (1 - r2), s * r2], -1)


def mouth_triangles() -> np.ndarray:
    """[18, 3] triangles spanning the inner-lip opening: a strip between the upper inner lip
    (78 ... 308) and the lower one (78 ... 308), which collapses onto the lip line when the lips
    close."""
    upper = list(UPPER_INNER_LIP)
    lower = [LIP_CORNERS[0]] + list(INNER_LIP[11:][::-1]) + [LIP_CORNERS[1]]
    tris = []
    for j in range(10):
        for tri in ((upper[j], upper[j + 1], lower[j + 1]), (upper[j], lower[j + 1], lower[j])):
            if len(set(tri)) == 3:
                tris.append(tri)
    return np.array(tris, np.int64)


def _open_frame(ds) -> int:
    """The training frame at the 90th percentile of the inner-lip opening (13 - 14): an open mouth,
    not an outlier."""
    train = np.asarray(ds.train_ids)
    res = np.asarray(ds.residuals)[train]
    neutral = np.asarray(ds.neutral, np.float64)
    gap = np.linalg.norm((neutral[13] + res[:, 13]) - (neutral[14] + res[:, 14]), axis=1)
    order = np.argsort(gap, kind="stable")
    return int(train[order[min(len(order) - 1, int(0.9 * len(order)))]])


def seed_avatar(ds, cfg: SeedConfig, rng: np.random.Generator, frame: int | None = None) -> tuple[Avatar, dict]:
    """-> (Avatar, info). `ds` is a prepared Dataset; colours come from `frame` (default: the
    training frame closest to the neutral face)."""
    train = ds.train_ids
    if frame is None:
        norms = np.linalg.norm(np.asarray(ds.residuals)[train].reshape(len(train), -1), axis=1)
        frame = int(train[int(np.argmin(norms))])
    image = ds.frame(frame)
    pose = np.asarray(ds.head_pose[frame], np.float64)
    rot, trans = pose[:3, :3], pose[:3, 3]
    intr = (ds.fx, ds.fy, ds.cx, ds.cy)
    neutral = np.asarray(ds.neutral, np.float64)
    mesh = neutral + np.asarray(ds.residuals[frame], np.float64)
    tris = np.asarray(ds.triangles, np.int64)

    def colours_of(head_points, head_points_in_frame=None):
        pts = head_points if head_points_in_frame is None else head_points_in_frame
        return _sample_colours(image, _project(pts @ rot.T + trans, *intr))

    # Face: k points per triangle (k + lip_per_triangle on the lips: small, dense lips that meet
    # when they close), barycentric skinning to its three vertices.
    k = cfg.face_per_triangle
    lip_set = np.array(INNER_LIP + LIP_POINTS)
    on_lips = np.isin(tris, lip_set).any(1)
    counts = np.where(on_lips, k + cfg.lip_per_triangle, k)
    bary = _barycentric(rng, int(counts.sum()))  # [P, 3]
    face_vids = np.repeat(tris, counts, axis=0)
    area = 0.5 * np.linalg.norm(np.cross(neutral[tris[:, 1]] - neutral[tris[:, 0]],
                                         neutral[tris[:, 2]] - neutral[tris[:, 0]]), axis=1)
    face_scale = np.repeat(np.sqrt(area / np.maximum(counts, 1)), counts) * 0.8
    # Lip margins: points along each edge of the inner-lip ring, bound to its two vertices, so the
    # upper and lower margins coincide when the lips close.
    e = cfg.lip_edge_points
    ring = np.array(INNER_LIP)
    edges = np.stack([ring, np.roll(ring, -1)], 1)  # [20, 2]
    u = (np.arange(e) + rng.random((len(edges), e))) / max(e, 1)  # [20, e] stratified along each edge
    edge_w = np.stack([1 - u, u, np.zeros_like(u)], -1).reshape(-1, 3)
    edge_vids = np.concatenate([np.repeat(edges, e, axis=0), np.repeat(edges[:, :1], e, axis=0)], 1)
    edge_len = np.linalg.norm(neutral[edges[:, 1]] - neutral[edges[:, 0]], axis=1)
    edge_scale = np.repeat(np.maximum(edge_len, 1e-4) / max(e, 1), e) * 0.8
    face_vids = np.concatenate([face_vids, edge_vids])
    bary = np.concatenate([bary, edge_w])
    face_scale = np.concatenate([face_scale, edge_scale])
    face_pts = np.einsum("pk,pkc->pc", bary, neutral[face_vids])
    face_in_frame = np.einsum("pk,pkc->pc", bary, mesh[face_vids])
    face_col = colours_of(face_pts, face_in_frame)

    # Mouth interior (teeth, tongue): on the triangles spanning the inner-lip opening, 0.3-1.5 cm
    # behind it, skinned barycentrically to the upper and lower lip: they fill the opening of an open
    # mouth and fold onto the lip line, behind the lips, when the lips close. Placed by the areas of
    # an open training frame (the neutral is the rest face, where the opening may be closed).
    m = cfg.mouth_points
    open_mesh = neutral + np.asarray(ds.residuals[_open_frame(ds)], np.float64)
    mtris = mouth_triangles()
    marea = 0.5 * np.linalg.norm(np.cross(open_mesh[mtris[:, 1]] - open_mesh[mtris[:, 0]],
                                          open_mesh[mtris[:, 2]] - open_mesh[mtris[:, 0]]), axis=1)
    prob = marea / marea.sum() if marea.sum() > 0 else np.full(len(mtris), 1.0 / len(mtris))
    mouth_vids = mtris[rng.choice(len(mtris), m, p=prob)]
    mouth_w = _barycentric(rng, m)
    mouth_pts = np.einsum("pk,pkc->pc", mouth_w, neutral[mouth_vids])
    mouth_pts[:, 2] += rng.uniform(0.003, 0.015, m)
    mouth_col = np.tile(np.array([[0.35, 0.15, 0.15]], np.float32), (m, 1))

    # Rigid head: a loose ellipsoid around the mesh, behind the face surface (hair, ears, neck top).
    lo, hi = neutral[:468].min(0), neutral[:468].max(0)
    c, half = (lo + hi) / 2, (hi - lo) / 2 * np.array([2.0, 1.5, 1.8])
    cand = rng.uniform(-1, 1, (cfg.rigid_points * 4, 3))
    cand = cand[np.linalg.norm(cand, axis=1) <= 1][: cfg.rigid_points * 2] * half + c
    nearest = np.argmin(np.linalg.norm(cand[:, None, :2] - neutral[None, :468, :2], axis=-1), axis=1)
    behind = cand[:, 2] >= neutral[nearest, 2] - 0.004
    above_chin = cand[:, 1] <= neutral[CHIN, 1] + 0.01
    rigid_pts = cand[behind & above_chin][: cfg.rigid_points]
    rigid_col = colours_of(rigid_pts)

    # Static torso and neck: person pixels below the chin, back-projected at the head's depth.
    person = ds.mask("person", frame) > 127
    chin_v = _project(mesh[[CHIN]] @ rot.T + trans, *intr)[0, 1]
    ys, xs = np.nonzero(person)
    below = ys > chin_v - 4
    ys, xs = ys[below], xs[below]
    depth = float(trans[2]) + 0.02
    if len(xs):
        sel = rng.integers(0, len(xs), cfg.static_points)
        uv = np.stack([xs[sel], ys[sel]], 1).astype(np.float64) + rng.uniform(-0.5, 0.5, (len(sel), 2))
        z = depth + rng.uniform(-0.02, 0.04, len(sel))
        static_pts = np.stack([(uv[:, 0] - ds.cx) * z / ds.fx, (uv[:, 1] - ds.cy) * z / ds.fy, z], 1)
        static_col = _sample_colours(image, uv)
    else:
        static_pts, static_col = np.zeros((0, 3)), np.zeros((0, 3), np.float32)
    pixel = depth / ds.fx  # metres per pixel at the head

    groups = [
        (face_pts, face_col, face_scale, 0.7, FACE, face_vids, bary),
        (mouth_pts, mouth_col, np.full(m, 0.002), 0.5, FACE, mouth_vids, mouth_w),
        (rigid_pts, rigid_col, np.full(len(rigid_pts), 0.004), 0.1, RIGID, None, None),
        (static_pts, static_col, np.full(len(static_pts), 2.5 * pixel), 0.3, STATIC, None, None),
    ]
    kk = sh_coeff_count(cfg.sh_degree)
    cols = {name: [] for name in ("means", "scales", "opacity", "rgb", "group", "vids", "w")}
    for pts, col, scale, opacity, group, vids, w in groups:
        n = len(pts)
        cols["means"].append(pts)
        cols["scales"].append(np.asarray(scale, np.float64).reshape(n))
        cols["opacity"].append(np.full(n, opacity))
        cols["rgb"].append(col)
        cols["group"].append(np.full(n, group))
        cols["vids"].append(np.zeros((n, 3), np.int64) if vids is None else vids)
        cols["w"].append(np.zeros((n, 3)) if w is None else w)
    cat = {k_: np.concatenate(v) for k_, v in cols.items()}
    n = len(cat["means"])
    sh = np.zeros((n, kk, 3), np.float32)
    sh[:, 0] = rgb_to_sh_dc(np.clip(cat["rgb"], 0.02, 0.98))
    quats = np.zeros((n, 4))
    quats[:, 0] = 1
    op = np.clip(cat["opacity"], 1e-3, 1 - 1e-3)

    def t_(a, dtype=torch.float32):
        return torch.tensor(np.asarray(a), dtype=dtype)  # a copy: the dataset's arrays are read-only

    avatar = Avatar(t_(cat["means"]), t_(np.log(np.repeat(cat["scales"][:, None], 3, 1))), t_(quats),
                    t_(np.log(op / (1 - op))), t_(sh), t_(cat["group"], torch.int64),
                    t_(cat["vids"], torch.int64), t_(cat["w"]), reference_pose=t_(pose))
    n_lips = int(on_lips.sum() * cfg.lip_per_triangle + len(edges) * e)
    info = {"seed_frame": frame, "face": len(face_pts), "lips": n_lips, "mouth": m, "rigid": len(rigid_pts),
            "static": len(static_pts), "chin_v": float(chin_v)}
    return avatar, info
