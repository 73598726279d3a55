"""The binary motion frame: one frame's motion (what the render step takes: the deformation D, the head
pose, the torso's motion) and optionally its 40 ms of sound, as pdgs-serve sends it to a page that
renders in the browser and as a static page's motion.bin stores it (docs/live.md, "Motion frames").

Little-endian, 208-byte header, then D, then the samples:

    offset  type         field
    0       4 bytes      magic b"PDMF"
    4       u32          frame index
    8       u16          V, the mesh vertices of D
    10      u8           D's encoding: 1 float32, 2 float16
    11      u8           0 (reserved)
    12      u16          S, samples that follow D (0, or 640: the frame's 40 ms at 16 kHz)
    14      u16          0 (reserved)
    16      f64 [3, 4]   the head -> camera pose, rows 0-2 (row 3 is 0 0 0 1)
    112     f64 [3, 4]   the torso's motion since the reference, [A | s]
    208     [V, 3]       D, head coordinates, metres, in its encoding (12 V or 6 V bytes)
    ...     i16 [S]      the samples
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

import numpy as np

from pdgs.errors import FormatError

MAGIC = b"PDMF"
HEADER = struct.Struct("<4sIHBBHH")  # 16 bytes, then the pose and the torso (f64 [12] each)
HEADER_BYTES = 208
FLOAT32, FLOAT16 = 1, 2
_DTYPES = {FLOAT32: np.dtype("<f4"), FLOAT16: np.dtype("<f2")}


@dataclass
class MotionFrame:
    index: int
    deform: np.ndarray          # [V, 3] float32
    pose: np.ndarray            # [4, 4] float64
    torso: np.ndarray           # [3, 4] float64
    samples: np.ndarray | None  # [S] int16, or None


def frame_bytes(num_vertices: int, encoding: int = FLOAT32, samples: int = 0) -> int:
    return HEADER_BYTES + num_vertices * 3 * _DTYPES[encoding].itemsize + 2 * samples


def encode(index: int, deform: np.ndarray | None, pose: np.ndarray, torso: np.ndarray | None = None,
           samples: np.ndarray | None = None, encoding: int = FLOAT32, num_vertices: int | None = None) -> bytes:
    """One frame -> bytes. deform [V, 3] (None: zeros of num_vertices), pose [4, 4], torso [3, 4]
    (None: the identity), samples [S] float32 in [-1, 1] or int16 (None: no sound)."""
    if encoding not in _DTYPES:
        raise ValueError(f"encoding must be {FLOAT32} (float32) or {FLOAT16} (float16), got {encoding}")
    if deform is None:
        deform = np.zeros((num_vertices or 0, 3), np.float32)
    deform = np.asarray(deform)
    if deform.ndim != 2 or deform.shape[1] != 3:
        raise ValueError(f"deform must be [V, 3], got {deform.shape}")
    pose = np.asarray(pose, np.float64)
    torso = np.eye(3, 4) if torso is None else np.asarray(torso, np.float64)
    if pose.shape != (4, 4) or torso.shape != (3, 4):
        raise ValueError(f"pose must be [4, 4] and torso [3, 4], got {pose.shape} and {torso.shape}")
    pcm = b""
    if samples is not None:
        s = np.asarray(samples)
        if s.dtype != np.int16:
            s = (np.clip(s, -1.0, 1.0) * 32767.0).astype(np.int16)
        pcm = s.astype("<i2").tobytes()
    head = HEADER.pack(MAGIC, index, deform.shape[0], encoding, 0, len(pcm) // 2, 0)
    return (head + pose[:3].astype("<f8").tobytes() + torso.astype("<f8").tobytes()
            + deform.astype(_DTYPES[encoding]).tobytes() + pcm)


def decode(data: bytes) -> MotionFrame:
    """bytes -> MotionFrame; FormatError (one line) when they are not one whole motion frame."""
    if len(data) < HEADER_BYTES:
        raise FormatError(f"a motion frame has at least {HEADER_BYTES} bytes, got {len(data)}")
    magic, index, v, encoding, _, s, _ = HEADER.unpack_from(data)
    if magic != MAGIC:
        raise FormatError(f"not a motion frame (magic {magic!r}, expected {MAGIC!r})")
    if encoding not in _DTYPES:
        raise FormatError(f"motion frame {index}: unknown deformation encoding {encoding}")
    if len(data) != frame_bytes(v, encoding, s):
        raise FormatError(f"motion frame {index}: {len(data)} bytes, its header says {frame_bytes(v, encoding, s)}")
    pose = np.eye(4)
    pose[:3] = np.frombuffer(data, "<f8", 12, 16).reshape(3, 4)
    torso = np.frombuffer(data, "<f8", 12, 112).reshape(3, 4).copy()
    dtype = _DTYPES[encoding]
    deform = np.frombuffer(data, dtype, 3 * v, HEADER_BYTES).reshape(v, 3).astype(np.float32)
    samples = None
    if s:
        samples = np.frombuffer(data, "<i2", s, HEADER_BYTES + 3 * v * dtype.itemsize).copy()
    return MotionFrame(index, deform, pose, torso, samples)
