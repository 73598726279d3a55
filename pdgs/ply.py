"""The standard 3DGS PLY format (as written by the original 3DGS code and read by every 3DGS
viewer): one `vertex` element with x y z [nx ny nz] f_dc_0..2 [f_rest_0..] opacity scale_0..2
rot_0..3. f_rest is channel-major (all of R's higher coefficients, then G's, then B's); opacity
and scales are raw (before sigmoid and exp); rot is (w, x, y, z). See docs/ply-format.md.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from pdgs.atomic import atomic_path
from pdgs.errors import FormatError
from pdgs.gaussians import GaussianCloud, sh_coeff_count

_PLY_TYPES = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1",
    "short": "i2", "int16": "i2", "ushort": "u2", "uint16": "u2",
    "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
}
_REQUIRED = ["x", "y", "z", "f_dc_0", "f_dc_1", "f_dc_2", "opacity",
             "scale_0", "scale_1", "scale_2", "rot_0", "rot_1", "rot_2", "rot_3"]


def _parse_header(f, name: str) -> tuple[str, int, list[tuple[str, str]]]:
    if f.readline().strip() != b"ply":
        raise FormatError(f"{name}: not a PLY file (no 'ply' magic line)")
    fmt = None
    elements: list[tuple[str, int, list[tuple[str, str]]]] = []
    while True:
        line = f.readline()
        if not line:
            raise FormatError(f"{name}: PLY header has no end_header line (truncated?)")
        words = line.decode("ascii", "replace").split()
        if not words or words[0] in ("comment", "obj_info"):
            continue
        if words[0] == "end_header":
            break
        if words[0] == "format":
            fmt = words[1] if len(words) > 1 else ""
        elif words[0] == "element" and len(words) == 3:
            elements.append((words[1], int(words[2]), []))
        elif words[0] == "property" and elements:
            if words[1] == "list":
                elements[-1][2].append((words[-1], "list"))
            elif len(words) == 3 and words[1] in _PLY_TYPES:
                elements[-1][2].append((words[2], _PLY_TYPES[words[1]]))
            else:
                raise FormatError(f"{name}: unsupported PLY property line {line.strip()!r}")
        else:
            raise FormatError(f"{name}: malformed PLY header line {line.strip()!r}")
    if fmt not in ("binary_little_endian", "binary_big_endian", "ascii"):
        raise FormatError(f"{name}: unsupported PLY format {fmt!r}")
    others = [e[0] for e in elements if e[0] != "vertex"]
    if others or len(elements) != 1:
        raise FormatError(
            f"{name}: expected a single 'vertex' element of Gaussians, found elements "
            f"{[e[0] for e in elements]} (a mesh or a compressed splat PLY is not a 3DGS PLY)")
    _, count, props = elements[0]
    if any(t == "list" for _, t in props):
        raise FormatError(f"{name}: list properties in the vertex element are not a 3DGS layout")
    return fmt, count, props


def read_ply(path: str | os.PathLike) -> GaussianCloud:
    """Read a 3DGS PLY file. Raises FormatError with one clear line on any deviation."""
    path = Path(path)
    name = str(path)
    try:
        f = open(path, "rb")
    except OSError as exc:
        raise FormatError(f"{name}: cannot open ({exc.strerror})") from None
    with f:
        fmt, count, props = _parse_header(f, name)
        names = [p for p, _ in props]
        missing = [p for p in _REQUIRED if p not in names]
        if missing:
            raise FormatError(f"{name}: PLY lacks the 3DGS properties {', '.join(missing)}")
        endian = ">" if fmt == "binary_big_endian" else "<"
        dtype = np.dtype([(p, endian + t) for p, t in props])
        if fmt == "ascii":
            rows = [f.readline() for _ in range(count)]
            if count and not rows[-1].strip():
                raise FormatError(f"{name}: truncated: fewer than {count} vertex lines")
            try:
                table = np.loadtxt(rows, dtype=np.float64, ndmin=2)
            except ValueError as exc:
                raise FormatError(f"{name}: unreadable ASCII vertex data ({exc})") from None
            if table.shape != (count, len(names)):
                raise FormatError(f"{name}: ASCII vertex data has shape {table.shape}")
            data = {p: table[:, i] for i, p in enumerate(names)}
        else:
            raw = f.read(count * dtype.itemsize)
            if len(raw) < count * dtype.itemsize:
                raise FormatError(
                    f"{name}: truncated: {count} Gaussians need {count * dtype.itemsize} bytes of "
                    f"vertex data, the file has {len(raw)}")
            arr = np.frombuffer(raw, dtype=dtype, count=count)
            data = {p: arr[p] for p in names}
    rest = sorted((p for p in names if p.startswith("f_rest_")), key=lambda p: int(p[7:]))
    if rest != [f"f_rest_{i}" for i in range(len(rest))]:
        raise FormatError(f"{name}: f_rest properties are not numbered 0..{len(rest) - 1}")
    if len(rest) % 3 or (len(rest) // 3 + 1) not in (1, 4, 9, 16):
        raise FormatError(f"{name}: {len(rest)} f_rest properties is not an SH degree 0-3 layout")
    k = len(rest) // 3 + 1

    def stack(cols: list[str]) -> np.ndarray:
        return np.stack([np.asarray(data[c], np.float32) for c in cols], axis=-1)

    sh = np.zeros((count, k, 3), np.float32)
    sh[:, 0] = stack(["f_dc_0", "f_dc_1", "f_dc_2"])
    if k > 1:
        sh[:, 1:] = stack(rest).reshape(count, 3, k - 1).transpose(0, 2, 1)
    return GaussianCloud(
        means=stack(["x", "y", "z"]),
        log_scales=stack(["scale_0", "scale_1", "scale_2"]),
        quats=stack(["rot_0", "rot_1", "rot_2", "rot_3"]),
        opacity_raw=np.asarray(data["opacity"], np.float32),
        sh=sh,
    )


def ply_bytes(cloud: GaussianCloud) -> bytes:
    n, k = len(cloud), cloud.sh.shape[1]
    cols = ["x", "y", "z", "nx", "ny", "nz", "f_dc_0", "f_dc_1", "f_dc_2"]
    cols += [f"f_rest_{i}" for i in range(3 * (k - 1))]
    cols += ["opacity", "scale_0", "scale_1", "scale_2", "rot_0", "rot_1", "rot_2", "rot_3"]
    table = np.concatenate([
        cloud.means, np.zeros((n, 3), np.float32), cloud.sh[:, 0],
        cloud.sh[:, 1:].transpose(0, 2, 1).reshape(n, 3 * (k - 1)),
        cloud.opacity_raw[:, None], cloud.log_scales, cloud.quats,
    ], axis=1).astype("<f4")
    header = "ply\nformat binary_little_endian 1.0\n"
    header += f"element vertex {n}\n" + "".join(f"property float {c}\n" for c in cols)
    header += "end_header\n"
    return header.encode("ascii") + np.ascontiguousarray(table).tobytes()


def write_ply(path: str | os.PathLike, cloud: GaussianCloud) -> None:
    """Write `cloud` as a standard binary little-endian 3DGS PLY, atomically."""
    assert cloud.sh.shape[1] == sh_coeff_count(cloud.sh_degree)
    with atomic_path(path) as tmp:
        tmp.write_bytes(ply_bytes(cloud))
