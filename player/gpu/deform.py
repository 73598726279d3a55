"""The deform stage on the GPU: poses a bundle's Gaussians for each frame (shaders/deform.wgsl),
recorded in the renderer's frame encoder before `project` and writing its means and quats."""

from __future__ import annotations

import numpy as np

from pdgs.player.gpu.encoding import run_kernel
from pdgs.player.gpu.layouts import GAUSSIAN_BINDING_DTYPE, HEAD_POSE_DTYPE
from pdgs.player.gpu.shaders import kernel
from pdgs.player.posing import head_motion, quat_from_rotmat
from pdgs.torso_motion import as_motion

WORKGROUP = 64


def head_pose_record(pose: np.ndarray, num_gaussians: int, num_vertices: int,
                     reference_pose: np.ndarray | None = None, torso: np.ndarray | None = None) -> np.ndarray:
    """The HeadPose uniform of a head -> camera pose [4, 4] (and the head's motion since
    reference_pose, identity when None; the torso's motion torso [3, 4] [A | s] or [3] a translation,
    the identity when None), shape [] of HEAD_POSE_DTYPE."""
    pose = np.asarray(pose, np.float64)
    if pose.shape != (4, 4) or not np.all(np.isfinite(pose)):
        raise ValueError(f"a pose must be a finite 4x4 matrix, got shape {pose.shape}")
    torso = np.eye(3, 4) if torso is None else np.asarray(torso, np.float64)
    if torso.shape not in ((3,), (3, 4)) or not np.all(np.isfinite(torso)):
        raise ValueError(f"a torso motion must be 3 or 3 x 4 finite values, got shape {torso.shape}")
    torso = as_motion(torso)
    rel = np.eye(4) if reference_pose is None else head_motion(pose, reference_pose)
    rec = np.zeros((), HEAD_POSE_DTYPE)
    for i in range(3):
        rec[f"rot_row{i}"] = pose[i, :4]
        rec[f"rel_row{i}"] = rel[i, :4]
    rec["quat"] = quat_from_rotmat(pose[:3, :3])
    rec["rel_quat"] = quat_from_rotmat(rel[:3, :3])
    for i in range(3):
        rec[f"torso_row{i}"] = torso[i]
    rec["counts"] = (num_gaussians, num_vertices, 0, 0)
    return rec


def binding_records(group: np.ndarray, bind_vertices: np.ndarray, bind_weights: np.ndarray,
                    follow: np.ndarray | None = None) -> np.ndarray:
    """group [N], bind_vertices [N, 3], bind_weights [N, 3], follow [N] or None -> [N] of
    GAUSSIAN_BINDING_DTYPE."""
    n = len(group)
    rec = np.zeros(n, GAUSSIAN_BINDING_DTYPE)
    rec["vertices"][:, :3] = bind_vertices
    rec["vertices"][:, 3] = group
    rec["weights"][:, :3] = bind_weights
    if follow is not None:
        rec["weights"][:, 3] = follow
    return rec


def _pad4(a: np.ndarray) -> np.ndarray:
    out = np.zeros((len(a), 4), np.float32)
    out[:, : a.shape[1]] = a
    return out


class GpuDeformer:
    """Poses the renderer's scene each frame: set_frame(D, pose), then renderer.render(camera).

    The renderer must hold the bundle's cloud already (set_scene); this adds its "deform" pre-pass.
    canonical_means [N, 3] and canonical_quats [N, 4] come from posing.canonical_head_space; follow
    [N] is the bundle's (None: zeros).
    """

    def __init__(self, renderer, canonical_means: np.ndarray, canonical_quats: np.ndarray, group: np.ndarray,
                 bind_vertices: np.ndarray, bind_weights: np.ndarray, num_vertices: int,
                 follow: np.ndarray | None = None, reference_pose: np.ndarray | None = None):
        import wgpu

        n = renderer.num_gaussians
        for name, a, width in (("canonical_means", canonical_means, 3), ("canonical_quats", canonical_quats, 4),
                               ("bind_vertices", bind_vertices, 3), ("bind_weights", bind_weights, 3)):
            if np.shape(a) != (n, width):
                raise ValueError(f"{name} must be [{n}, {width}], got {np.shape(a)}")
        if np.shape(group) != (n,):
            raise ValueError(f"group must be [{n}], got {np.shape(group)}")
        if follow is not None and np.shape(follow) != (n,):
            raise ValueError(f"follow must be [{n}], got {np.shape(follow)}")
        self.reference_pose = reference_pose
        self.renderer = renderer
        self.device = renderer.device
        self.num_gaussians = n
        self.num_vertices = int(num_vertices)
        u = wgpu.BufferUsage
        dev, q = self.device, self.device.queue

        def storage(label: str, data: np.ndarray):
            buf = dev.create_buffer(label=label, size=max(16, data.nbytes), usage=u.STORAGE | u.COPY_DST)
            if data.nbytes:
                q.write_buffer(buf, 0, np.ascontiguousarray(data))
            return buf

        self._canonical_means = storage("canonical_means", _pad4(np.asarray(canonical_means, np.float32)))
        self._canonical_quats = storage("canonical_quats", np.asarray(canonical_quats, np.float32))
        self._bindings = storage("gaussian_bindings", binding_records(group, bind_vertices, bind_weights, follow))
        self._offsets = storage("vertex_offsets", np.zeros((max(1, self.num_vertices), 4), np.float32))
        self._pose = dev.create_buffer(label="head_pose", size=HEAD_POSE_DTYPE.itemsize,
                                       usage=u.UNIFORM | u.COPY_DST)
        self._kernel = kernel(dev, "deform", WORKGROUP=WORKGROUP)
        self._offsets_host = np.zeros((self.num_vertices, 4), np.float32)  # [V, 4] staging, reused
        self.set_frame(None, np.eye(4))
        renderer.add_pre_pass("deform", self._record)

    def set_frame(self, deform: np.ndarray | None, pose: np.ndarray, torso: np.ndarray | None = None) -> None:
        """Queue the frame's vertex motion D [V, 3] (None: no motion), head pose [4, 4] and torso
        motion [3, 4] or [3] (None: the torso at the reference)."""
        q = self.device.queue
        if deform is not None:
            if np.shape(deform) != (self.num_vertices, 3):
                raise ValueError(f"deform must be [{self.num_vertices}, 3], got {np.shape(deform)}")
            self._offsets_host[:, :3] = deform
        else:
            self._offsets_host[:] = 0
        if self.num_vertices:
            q.write_buffer(self._offsets, 0, self._offsets_host)
        q.write_buffer(self._pose, 0, head_pose_record(pose, self.num_gaussians, self.num_vertices,
                                                       self.reference_pose, torso).tobytes())

    def _record(self, cpass) -> None:
        b = self.renderer.scene_buffers
        run_kernel(cpass, self.renderer.binds, self._kernel, -(-self.num_gaussians // WORKGROUP),
                   pose=self._pose, canonical_means=self._canonical_means, canonical_quats=self._canonical_quats,
                   bindings=self._bindings, vertex_offsets=self._offsets, means=b["means"], quats=b["quats"])
