"""The avatar's Gaussians and how they move: three groups bound to the proxy mesh, the rigid head
or nothing, posed into camera coordinates for rendering.

Groups (`group` [N] int64, ids in pdgs.groups):
  STATIC (0): torso and anything below the head; parameters in camera coordinates at the
              reference pose, each following the head's motion by its learned `follow` weight
              (1: moves as the head does, the neck; 0: moves as the torso does; between them the
              collar) and the torso's motion by 1 - follow.
  RIGID  (1): hair, ears, back of the head; head coordinates, follow the rigid head pose.
  FACE   (2): on the proxy mesh; head coordinates, follow the pose and the per-vertex
              deformation through fixed skinning: offset = sum_k w_k D[v_k] (3 vertices each).
Posing (frame t, head->camera pose [R | t], deformation D [V, 3] in head coordinates):
  mean_cam = R (mean + offset) + t, quat_cam = q(R) * quat   for RIGID and FACE,
  mean_cam = (1 - f) (A mean + s) + f (M mean + m), quat_cam = nlerp(1, q(M), f) * quat   for STATIC,
  with [M | m] = pose * reference_pose^-1 (the head's motion since the reference frame),
  f = clamp(follow, 0, 1) and [A | s] [3, 4] the torso's camera-space affine motion since the
  reference frame (identity when not given; trainer/torso.py; a translation s alone for a run of before).
Follow weights: one per Gaussian (`follow` [N], learned each on its own: runs of before), or a
smooth field over the reference camera's image plane (`follow_grid` [Gv, Gu] on the box
`follow_box` = (u0, v0, u1, v1) of u = x / z, v = y / z), each static Gaussian taking the field's
bilinear value where its mean projects: neighbours agree, so a collar cannot tear into Gaussians
that follow the head scattered among ones that do not. Then `follow` only keeps the values as last
sampled (the checkpoint's, and what the export writes).
View-dependent colour (SH) is evaluated with camera-frame directions (the camera is fixed).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from pdgs.groups import FACE, STATIC


def rotmat_to_quat(r: torch.Tensor) -> torch.Tensor:
    """r: [3, 3] rotation -> [4] unit quaternion (w, x, y, z), w >= 0 (Shepperd's method)."""
    m = r.double()
    xx, yy, zz = m[0, 0], m[1, 1], m[2, 2]
    a, b, c = m[2, 1] - m[1, 2], m[0, 2] - m[2, 0], m[1, 0] - m[0, 1]  # antisymmetric parts
    d, e, f = m[0, 1] + m[1, 0], m[0, 2] + m[2, 0], m[1, 2] + m[2, 1]  # symmetric parts
    diag = torch.stack([1 + xx + yy + zz, 1 + xx - yy - zz, 1 - xx + yy - zz, 1 - xx - yy + zz])
    cands = torch.stack([torch.stack([diag[0], a, b, c]), torch.stack([a, diag[1], d, e]),
                         torch.stack([b, d, diag[2], f]), torch.stack([c, e, f, diag[3]])])
    q = cands[torch.argmax(diag)]
    q = q / q.norm()
    return (q * torch.sign(q[0]) if q[0] != 0 else q).to(r.dtype)


def quat_multiply(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Hamilton product a * b, (w, x, y, z); a [..., 4], b [..., 4]."""
    aw, ax, ay, az = a.unbind(-1)
    bw, bx, by, bz = b.unbind(-1)
    return torch.stack([
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    ], -1)


def head_motion(pose: torch.Tensor, reference_pose: torch.Tensor) -> torch.Tensor:
    """[4, 4] camera -> camera motion of the head from the reference pose to `pose` (both head ->
    camera): pose * reference_pose^-1, the rigid inverse taken in closed form."""
    r, t = reference_pose[:3, :3], reference_pose[:3, 3]
    inv = torch.eye(4, dtype=pose.dtype, device=pose.device)
    inv[:3, :3], inv[:3, 3] = r.T, -(r.T @ t)
    return pose @ inv


def nlerp_identity(q: torch.Tensor, f: torch.Tensor) -> torch.Tensor:
    """q [4] unit (w >= 0), f [N, 1] in [0, 1] -> [N, 4] the normalised blend (1 - f) * 1 + f * q."""
    ident = torch.tensor([1.0, 0.0, 0.0, 0.0], dtype=q.dtype, device=q.device)
    blend = (1.0 - f) * ident + f * q
    return blend / blend.norm(dim=-1, keepdim=True)


def torso_moved(x: torch.Tensor, torso: torch.Tensor) -> torch.Tensor:
    """x [N, 3] moved by the torso's motion: [3, 4] the affine [A | s] (A x + s) or [3] a translation."""
    if torso.shape == (3, 4):
        return x @ torso[:, :3].T + torso[:, 3]
    return x + torso


def _grid_size(box, cell: float) -> tuple[int, int]:
    """(Gu, Gv): nodes `cell` apart over box (u0, v0, u1, v1), at least 2 each way."""
    u0, v0, u1, v1 = (float(b) for b in box)
    return tuple(max(2, int(round((hi - lo) / cell)) + 1) for lo, hi in ((u0, u1), (v0, v1)))


class Avatar(nn.Module):
    """N Gaussians (raw parameters as in the 3DGS PLY) with their group and mesh binding."""

    PARAMS = ("means", "log_scales", "quats", "opacity_raw", "sh_dc", "sh_rest", "follow")

    def __init__(self, means, log_scales, quats, opacity_raw, sh, group, bind_vertices, bind_weights,
                 follow=None, reference_pose=None, follow_grid=None, follow_box=None):
        super().__init__()
        n = means.shape[0]
        assert sh.ndim == 3 and sh.shape[0] == n and group.shape == (n,)
        assert bind_vertices.shape == (n, 3) and bind_weights.shape == (n, 3)
        self.means = nn.Parameter(means.float().clone())  # [N, 3]
        self.log_scales = nn.Parameter(log_scales.float().clone())  # [N, 3]
        self.quats = nn.Parameter(quats.float().clone())  # [N, 4]
        self.opacity_raw = nn.Parameter(opacity_raw.float().clone())  # [N]
        self.sh_dc = nn.Parameter(sh[:, :1].float().clone())  # [N, 1, 3]
        self.sh_rest = nn.Parameter(sh[:, 1:].float().clone())  # [N, K-1, 3]
        self.register_buffer("group", group.long().clone())  # [N]
        self.register_buffer("bind_vertices", bind_vertices.long().clone())  # [N, 3]
        self.register_buffer("bind_weights", bind_weights.float().clone())  # [N, 3]
        # [N] how far each STATIC Gaussian follows the head (clamped to [0, 1]; 0 for a run of before)
        self.follow = nn.Parameter(torch.zeros(n) if follow is None else follow.float().clone())
        ref = torch.eye(4) if reference_pose is None else torch.as_tensor(reference_pose).float()
        self.register_buffer("reference_pose", ref.clone())  # [4, 4] head -> camera at the seed frame
        self.register_parameter("follow_grid", None)  # [Gv, Gu] the follow field, or None: a weight per Gaussian
        self.register_buffer("follow_box", torch.zeros(4))  # [4] (u0, v0, u1, v1) the field's box
        if follow_grid is not None:
            self.follow_grid = nn.Parameter(torch.as_tensor(follow_grid).float().clone())
            self.follow_box = torch.as_tensor(follow_box).float().clone().to(self.follow_grid.device)

    def use_follow_field(self, box: tuple[float, float, float, float], cell: float) -> None:
        """Follow weights from a field over `box` (u0, v0, u1, v1 of x / z, y / z), nodes `cell`
        apart (in u units), starting from 0 (nothing follows, as the per-Gaussian weights start)."""
        gu, gv = _grid_size(box, cell)
        self.follow_grid = nn.Parameter(torch.zeros(gv, gu, device=self.means.device))
        self.follow_box = torch.tensor(box, dtype=torch.float32, device=self.means.device)

    def _sample_field(self, grid: torch.Tensor, box: torch.Tensor) -> torch.Tensor:
        """grid [Gv, Gu, C] over box -> [N, C] its bilinear values where the means project (the
        positions detached: the field learns, the means do not move to where the field suits them)."""
        m = self.means.detach()
        uv = m[:, :2] / m[:, 2:3].clamp_min(1e-6)
        u0, v0, u1, v1 = box
        at = torch.stack([(uv[:, 0] - u0) / (u1 - u0), (uv[:, 1] - v0) / (v1 - v0)], -1) * 2 - 1  # [N, 2]
        out = F.grid_sample(grid.permute(2, 0, 1)[None], at[None, :, None, :], mode="bilinear",
                            padding_mode="border", align_corners=True)  # [1, C, N, 1]
        return out[0, :, :, 0].T

    def follow_weights(self) -> torch.Tensor:
        """[N] how far each Gaussian follows the head: clamp(follow, 0, 1) for static ones, 0 else;
        with a follow field, its bilinear value at the mean's (x / z, y / z) (the position detached:
        the field learns, the means do not move to where the field suits them)."""
        f = self.follow
        if self.follow_grid is not None:
            f = self._sample_field(self.follow_grid[..., None], self.follow_box)[:, 0]
        return f.clamp(0.0, 1.0) * (self.group == STATIC)

    def arguments(self) -> dict[str, torch.Tensor]:
        """The constructor's arguments that rebuild this avatar (a checkpoint's "avatar"); with a
        follow field, `follow` holds its values as sampled now."""
        out = {"means": self.means.detach(), "log_scales": self.log_scales.detach(), "quats": self.quats.detach(),
               "opacity_raw": self.opacity_raw.detach(), "sh": self.sh.detach(), "group": self.group,
               "bind_vertices": self.bind_vertices, "bind_weights": self.bind_weights,
               "follow": self.follow.detach(), "reference_pose": self.reference_pose}
        if self.follow_grid is not None:
            out.update(follow=self.follow_weights().detach(), follow_grid=self.follow_grid.detach(),
                       follow_box=self.follow_box)
        return out

    def __len__(self) -> int:
        return self.means.shape[0]

    @property
    def sh(self) -> torch.Tensor:
        return torch.cat([self.sh_dc, self.sh_rest], 1)

    def posed(self, pose: torch.Tensor, deform: torch.Tensor | None = None,
              torso: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
        """pose [4, 4] head->camera, deform [V, 3] or None, torso the torso's camera-space motion
        since the reference frame (trainer/torso.py: [3, 4] the affine [A | s], or [3] a translation
        s) or None -> render() arguments in camera space."""
        means = self.means
        if deform is not None:
            offset = (deform[self.bind_vertices] * self.bind_weights[..., None]).sum(1)  # [N, 3]
            means = means + offset * (self.group == FACE)[:, None]
        rot, trans = pose[:3, :3].to(means.dtype), pose[:3, 3].to(means.dtype)
        moving = (self.group != STATIC)[:, None]
        # the static group follows the head's motion since the reference, each by its weight
        rel = head_motion(pose.to(means.dtype), self.reference_pose.to(means.dtype))
        f = self.follow_weights()[:, None]
        static = means + f * (means @ rel[:3, :3].T + rel[:3, 3] - means)
        if torso is not None:  # what does not follow the head follows the torso
            static = static + (1.0 - f) * (torso_moved(means, torso.to(means.dtype)) - means)
        means = torch.where(moving, means @ rot.T + trans, static)
        q_pose = rotmat_to_quat(rot).expand_as(self.quats)
        q_rel = nlerp_identity(rotmat_to_quat(rel[:3, :3]), f)
        quats = torch.where(moving, quat_multiply(q_pose, self.quats), quat_multiply(q_rel, self.quats))
        return {"means": means, "log_scales": self.log_scales, "quats": quats,
                "opacity_raw": self.opacity_raw, "sh": self.sh}
