"""The bundle's posing math on the CPU (numpy): quaternions of rotations, head-space canonical
values from the reference pose, and a reference of the GPU deform stage for tests.

Quaternions are (w, x, y, z); poses are 4x4 head -> camera [R | t; 0 0 0 1].
"""

from __future__ import annotations

import numpy as np

from pdgs.groups import FACE, STATIC
from pdgs.torso_motion import as_motion


def quat_from_rotmat(r: np.ndarray) -> np.ndarray:
    """r [3, 3] rotation -> [4] unit quaternion (w, x, y, z), w >= 0 (Shepperd's method, float64:
    the same rule as the trainer's rotmat_to_quat)."""
    m = np.asarray(r, np.float64)
    xx, yy, zz = m[0, 0], m[1, 1], m[2, 2]
    a, b, c = m[2, 1] - m[1, 2], m[0, 2] - m[2, 0], m[1, 0] - m[0, 1]
    d, e, f = m[0, 1] + m[1, 0], m[0, 2] + m[2, 0], m[1, 2] + m[2, 1]
    diag = np.array([1 + xx + yy + zz, 1 + xx - yy - zz, 1 - xx + yy - zz, 1 - xx - yy + zz])
    cands = np.array([[diag[0], a, b, c], [a, diag[1], d, e], [b, d, diag[2], f], [c, e, f, diag[3]]])
    q = cands[int(np.argmax(diag))]
    q = q / np.linalg.norm(q)
    return q * np.sign(q[0]) if q[0] != 0 else q


def quat_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product a * b of [..., 4] quaternions (broadcasting)."""
    aw, ax, ay, az = np.moveaxis(np.asarray(a), -1, 0)
    bw, bx, by, bz = np.moveaxis(np.asarray(b), -1, 0)
    return np.stack([aw * bw - ax * bx - ay * by - az * bz,
                     aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw], -1)


def quat_conjugate(q: np.ndarray) -> np.ndarray:
    return np.asarray(q) * np.array([1.0, -1.0, -1.0, -1.0])


def canonical_head_space(means: np.ndarray, quats: np.ndarray, group: np.ndarray,
                         reference_pose: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Camera-space values at the reference pose -> the deform stage's canonical values.

    means [N, 3], quats [N, 4], group [N] -> (means [N, 3], quats [N, 4]) float32: groups 1-2 become
    head space, x_h = R_ref^T (x - t_ref), q_h = conj(q(R_ref)) * q; group 0 stays as it is.
    Computed in float64 so that posing at the reference pose gives the PLY back to float32 rounding.
    """
    ref = np.asarray(reference_pose, np.float64)
    rot, trans = ref[:3, :3], ref[:3, 3]
    moving = (np.asarray(group) != STATIC)[:, None]
    x = np.asarray(means, np.float64)
    q = np.asarray(quats, np.float64)
    x_h = (x - trans) @ rot  # row-vector form of R^T (x - t)
    q_h = quat_multiply(quat_conjugate(quat_from_rotmat(rot)), q)
    return (np.where(moving, x_h, x).astype(np.float32), np.where(moving, q_h, q).astype(np.float32))


def head_motion(pose: np.ndarray, reference_pose: np.ndarray) -> np.ndarray:
    """[4, 4] float64 camera -> camera motion of the head from the reference pose to `pose`
    (both head -> camera): pose * reference_pose^-1."""
    ref = np.asarray(reference_pose, np.float64)
    inv = np.eye(4)
    inv[:3, :3] = ref[:3, :3].T
    inv[:3, 3] = -ref[:3, :3].T @ ref[:3, 3]
    return np.asarray(pose, np.float64) @ inv


def pose_gaussians(means: np.ndarray, quats: np.ndarray, group: np.ndarray, bind_vertices: np.ndarray,
                   bind_weights: np.ndarray, deform: np.ndarray | None, pose: np.ndarray,
                   follow: np.ndarray | None = None, reference_pose: np.ndarray | None = None,
                   torso: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The deform stage in numpy (the GPU stage's reference): canonical means [N, 3] and quats
    [N, 4] as canonical_head_space returns them, group [N], bind_vertices [N, 3] int,
    bind_weights [N, 3], deform D [V, 3] or None, pose [4, 4], follow [N] in [0, 1] (static
    Gaussians follow the head's motion since reference_pose [4, 4] by it; None: none do), torso
    the torso's motion since then ([3, 4] the affine [A | s] or [3] a translation; static Gaussians
    follow it by 1 - follow; None: the identity) -> posed means [N, 3], quats [N, 4]."""
    pose = np.asarray(pose, np.float64)
    rot, trans = pose[:3, :3], pose[:3, 3]
    x = np.asarray(means, np.float64)
    group = np.asarray(group)
    if deform is not None:
        offset = (np.asarray(deform, np.float64)[bind_vertices] * bind_weights[..., None]).sum(1)
        x = x + offset * (group == FACE)[:, None]
    moving = (group != STATIC)[:, None]
    static, q_static = x, np.asarray(quats, np.float64)
    if follow is not None and np.any(follow > 0):
        rel = head_motion(pose, reference_pose)
        f = (np.asarray(follow, np.float64) * (group == STATIC))[:, None]
        static = x + f * (x @ rel[:3, :3].T + rel[:3, 3] - x)
        blend = (1.0 - f) * np.array([1.0, 0.0, 0.0, 0.0]) + f * quat_from_rotmat(rel[:3, :3])
        q_static = quat_multiply(blend / np.linalg.norm(blend, axis=1, keepdims=True), q_static)
    if torso is not None:
        keep = 1.0 - (np.zeros(len(x)) if follow is None else np.asarray(follow, np.float64))
        a = as_motion(torso)
        static = static + keep[:, None] * (x @ a[:, :3].T + a[:, 3] - x)
    posed = np.where(moving, x @ rot.T + trans, static)
    q = np.where(moving, quat_multiply(quat_from_rotmat(rot), quats), q_static)
    return posed.astype(np.float32), q.astype(np.float32)
