"""The one PNG writer: 8-bit RGB or grey images to standard PNG bytes (zlib, filter 0, no
dependencies beyond numpy), and an atomic file write. Reading is left to any decoder (cv2, PIL)."""

from __future__ import annotations

import os
import struct
import zlib

import numpy as np

from pdgs.pixels import to_rgb8

_SIGNATURE = b"\x89PNG\r\n\x1a\n"
_COLOUR_TYPE = {1: 0, 3: 2}  # channels -> PNG colour type (0 grey, 2 RGB)


def _chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))


def png_bytes(image: np.ndarray, level: int = 6) -> bytes:
    """PNG of `image`: [H, W, 3] RGB or [H, W] grey, uint8 (floats in [0, 1] go through to_rgb8).
    level: zlib compression 0-9 (1 for bulk masks, 6 the default)."""
    px = to_rgb8(image)
    if px.ndim == 2:
        px = px[..., None]
    if px.ndim != 3 or px.shape[2] not in _COLOUR_TYPE or px.shape[0] == 0 or px.shape[1] == 0:
        raise ValueError(f"png_bytes wants [H, W, 3] or [H, W], got {np.shape(image)}")
    h, w, c = px.shape
    rows = np.concatenate([np.zeros((h, 1), np.uint8), np.ascontiguousarray(px).reshape(h, c * w)], axis=1)
    header = struct.pack(">IIBBBBB", w, h, 8, _COLOUR_TYPE[c], 0, 0, 0)
    return (_SIGNATURE + _chunk(b"IHDR", header) + _chunk(b"IDAT", zlib.compress(rows.tobytes(), level))
            + _chunk(b"IEND", b""))


def write_png(path: str | os.PathLike, image: np.ndarray, level: int = 6) -> None:
    """Write `image` (see png_bytes) to `path` atomically, with the user's ordinary permissions."""
    from pdgs.atomic import atomic_write_bytes

    atomic_write_bytes(path, png_bytes(image, level))
