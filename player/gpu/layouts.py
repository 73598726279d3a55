"""Host-side layouts of the GPU structs in shaders/common/layout.wgsl: one numpy dtype per WGSL
struct (vec4 fields only, so std430 and numpy agree without padding rules), plus the constants
the host and the shaders share. tests/gpu/test_gpu_shaders.py checks sizes and offsets against the WGSL.

Id spaces (the buffers are named `<to>_from_<from>` after them):
  gaussian g      in [0, N): the scene's order (the cloud as uploaded)
  visible v       in [0, V): Gaussians that survived projection, in ascending g
  sorted s        in [0, V): visible Gaussians ordered by (view depth, g)
  intersection i  in [0, M): one (tile, s) pair per tile a Gaussian reaches; emitted s-major,
                             then stably sorted by tile, so each tile's list is in depth order
"""

from __future__ import annotations

import numpy as np

TILE_SIZE = 16
NO_SLOT = 0xFFFFFFFF
SLOT_NUM_VISIBLE = 0
SLOT_NUM_INTERSECTIONS = 1
NUM_COUNTERS = 4  # u32 slots in the counters buffer
SPLATS_PER_ROW = 1 << 10  # three rgba32float texels each
LIST_ROW = 1 << 12  # r32uint texels per row of an intersection-list texture
PARAMS_STRIDE = 256  # dynamic uniform offsets must be multiples of 256

_f4 = (np.float32, 4)
_u4 = (np.uint32, 4)

# struct Camera (uniform)
CAMERA_DTYPE = np.dtype([
    ("view_row0", _f4),   # world-to-camera rotation row 0 | translation x
    ("view_row1", _f4),
    ("view_row2", _f4),
    ("center", _f4),      # camera centre in world coordinates
    ("focal", _f4),       # fx, fy, cx, cy
    ("tan_fov", _f4),     # tan(fovx/2), tan(fovy/2), 1.3 x each
    ("background", _f4),
    ("image", _u4),       # width, height, tiles_x, tiles_y
    ("scene", _u4),       # N, sh_degree, K, 0
])

# struct Projected (storage, [N])
PROJECTED_DTYPE = np.dtype([
    ("xy_depth_opacity", _f4),
    ("conic_radius", _f4),
    ("colour", _f4),
    ("rect", _u4),
])

# struct PassParams (uniform, one record per dispatch at PARAMS_STRIDE)
PASS_PARAMS_DTYPE = np.dtype([
    ("length", np.uint32),
    ("count_slot", np.uint32),
    ("total_slot", np.uint32),
    ("shift", np.uint32),
    ("num_blocks", np.uint32),
    ("segment", np.uint32),
    ("capacity", np.uint32),
    ("pad0", np.uint32),
])

# struct HeadPose (uniform, the deform stage's per-frame pose)
HEAD_POSE_DTYPE = np.dtype([
    ("rot_row0", _f4),    # R row 0 | t x
    ("rot_row1", _f4),
    ("rot_row2", _f4),
    ("quat", _f4),        # q(R): w, x, y, z
    ("rel_row0", _f4),    # the head's motion since the reference, M = P P_ref^-1: row 0 | m x
    ("rel_row1", _f4),
    ("rel_row2", _f4),
    ("rel_quat", _f4),    # q(M)
    ("torso_row0", _f4),  # the torso's motion since the reference, [A | s]: row 0
    ("torso_row1", _f4),
    ("torso_row2", _f4),
    ("counts", _u4),      # N, V, 0, 0
])

# struct GaussianBinding (storage, [N])
GAUSSIAN_BINDING_DTYPE = np.dtype([
    ("vertices", _u4),    # v0, v1, v2 | group
    ("weights", _f4),     # w0, w1, w2 | follow (static: how far it follows the head)
])

# WGSL struct name -> dtype, for the layout test.
STRUCTS = {"Camera": CAMERA_DTYPE, "Projected": PROJECTED_DTYPE, "PassParams": PASS_PARAMS_DTYPE,
           "HeadPose": HEAD_POSE_DTYPE, "GaussianBinding": GAUSSIAN_BINDING_DTYPE}


def camera_record(camera, num_gaussians: int, sh_degree: int) -> np.ndarray:
    """The Camera uniform for a pdgs.camera.Camera, shape [] of CAMERA_DTYPE."""
    rec = np.zeros((), CAMERA_DTYPE)
    w2c = camera.world_to_camera
    rec["view_row0"] = w2c[0]
    rec["view_row1"] = w2c[1]
    rec["view_row2"] = w2c[2]
    rec["center"][:3] = camera.center
    rec["focal"] = (camera.fx, camera.fy, camera.cx, camera.cy)
    tx, ty = camera.tan_half_fov
    tx, ty = np.float32(tx), np.float32(ty)
    lim = np.float32(1.3)  # the clamp is computed in float32, as the reference does
    rec["tan_fov"] = (tx, ty, lim * tx, lim * ty)
    rec["background"][:3] = camera.background
    tiles_x = -(-camera.width // TILE_SIZE)
    tiles_y = -(-camera.height // TILE_SIZE)
    rec["image"] = (camera.width, camera.height, tiles_x, tiles_y)
    rec["scene"] = (num_gaussians, sh_degree, (sh_degree + 1) ** 2, 0)
    return rec
