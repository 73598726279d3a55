"""What the browser player (player/web/*.js) loads: the shaders composed from the installed package
exactly as player/gpu/shaders.py composes them for the Python player, with the host constants and
struct layouts they share (shaders.json), and a bundle's scene as GPU-ready arrays (avatar.json +
avatar.bin). docs/player.md, "The browser player's files", is the format; tests/web round-trips it."""

from __future__ import annotations

import hashlib
import json
from importlib import resources

import numpy as np

from pdgs.errors import FormatError

WEB_AVATAR_KIND = "pdgs-web-avatar"
WEB_AVATAR_VERSION = 2  # 2: GaussianBinding records of 8 words (version 1: 20)
SHADERS_VERSION = 1
# The renderer's modules, in package data (player/web/), copied into a static page's folder.
SCRIPT_FILES = ("gpu.js", "sort.js", "posing.js", "renderer.js", "avatar.js", "motion.js", "clock.js", "player.js")


def script_bytes(name: str) -> bytes:
    return resources.files("pdgs.player").joinpath("web", name).read_bytes()


def shader_manifest() -> dict:
    """Every stage's complete WGSL (the common files, then the stage: shaders.stage_source) with its
    @binding list, the renderer's constants and the numpy layouts of the structs the host writes."""
    from pdgs.player.gpu import layouts, renderer, shaders, sort

    stages = {}
    for name in shaders.stage_names():
        stages[name] = {"code": shaders.stage_source(name),
                        "bindings": [{"index": b.index, "name": b.name, "kind": b.kind}
                                     for b in shaders.parse_bindings(shaders.read_stage(name))]}
    structs = {name: {"size": dtype.itemsize, "fields": {f: dtype.fields[f][1] for f in dtype.names}}
               for name, dtype in layouts.STRUCTS.items()}
    constants = {
        "TILE_SIZE": layouts.TILE_SIZE, "SPLATS_PER_ROW": layouts.SPLATS_PER_ROW, "LIST_ROW": layouts.LIST_ROW,
        "NUM_COUNTERS": layouts.NUM_COUNTERS, "SLOT_NUM_VISIBLE": layouts.SLOT_NUM_VISIBLE,
        "SLOT_NUM_INTERSECTIONS": layouts.SLOT_NUM_INTERSECTIONS, "NO_SLOT": layouts.NO_SLOT,
        "PARAMS_STRIDE": layouts.PARAMS_STRIDE, "RASTER_SEGMENT": renderer.RASTER_SEGMENT,
        "RASTER_STRIPS": renderer.RASTER_STRIPS, "SORT_WORKGROUP": renderer.SORT_WORKGROUP,
        "SORT_ITEMS": renderer.SORT_ITEMS, "BOUND_MARGIN": renderer.BOUND_MARGIN, "MAX_TILES": renderer.MAX_TILES,
        "MAX_TEXTURE_ROWS": renderer.MAX_TEXTURE_ROWS, "WORKGROUP": renderer.WORKGROUP,
        "SCAN_WORKGROUP": 64, "SCAN_ITEMS": 16, "RADIX_BITS": sort.RADIX_BITS,
        "DYNAMIC_UNIFORM": shaders.DYNAMIC_UNIFORM,
    }
    return {"kind": "pdgs-shaders", "version": SHADERS_VERSION, "stages": stages, "structs": structs,
            "constants": constants}


def shader_manifest_bytes() -> bytes:
    return json.dumps(shader_manifest(), separators=(",", ":")).encode()


def _pad4(a: np.ndarray) -> np.ndarray:
    out = np.zeros((len(a), 4), np.float32)
    out[:, : a.shape[1]] = a
    return out


def scene_arrays(cloud, camera, canonical_means=None, canonical_quats=None, bindings=None,
                 plate: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """The GPU buffers of a scene as the Python renderer uploads them (GpuRenderer.set_scene,
    GpuDeformer): means, scales_opacity, quats [N, 4] float32, sh [N * K, 4] float32, the Camera
    uniform [64] uint32 (layouts.camera_record); a bundle's canonical_means / canonical_quats [N, 4]
    float32 and bindings [N, 8] uint32 (GAUSSIAN_BINDING_DTYPE records); the plate [H, W, 3] uint8."""
    from pdgs.player.gpu.layouts import camera_record

    n, k = len(cloud), cloud.sh.shape[1]
    scales = _pad4(cloud.log_scales)
    scales[:, 3] = cloud.opacity_raw
    sh = np.zeros((n, k, 4), np.float32)
    sh[:, :, :3] = cloud.sh
    cam = np.zeros(64, np.uint32)
    rec = camera_record(camera, n, cloud.sh_degree)
    cam[: rec.nbytes // 4] = np.frombuffer(rec.tobytes(), np.uint32)
    out = {"means": _pad4(cloud.means), "scales_opacity": scales,
           "quats": np.ascontiguousarray(cloud.quats, np.float32), "sh": sh.reshape(n * k, 4), "camera": cam}
    if canonical_means is not None:
        out["canonical_means"] = _pad4(np.asarray(canonical_means, np.float32))
        out["canonical_quats"] = np.ascontiguousarray(canonical_quats, np.float32)
        out["bindings"] = np.frombuffer(bindings.tobytes(), np.uint32).reshape(n, -1)
    if plate is not None:
        out["plate"] = np.ascontiguousarray(plate, np.uint8)
    return out


def plate_rgb8(background: np.ndarray) -> np.ndarray:
    """A bundle's plate [H, W, 3] float32 (PNG / 255) back to its uint8 values, exactly."""
    return np.rint(np.asarray(background, np.float64) * 255.0).astype(np.uint8)


def bundle_scene(bundle, scale: int = 1) -> tuple[dict, dict[str, np.ndarray]]:
    """A loaded bundle (player.bundle.Bundle) -> (the avatar.json fields, the arrays). scale: the
    picture at `scale` times the bundle's resolution (benchmarks), the plate resized to it."""
    from pdgs.player.gpu.deform import binding_records

    camera, plate = bundle.camera, plate_rgb8(bundle.background)
    if scale != 1:
        import cv2

        camera = scene_camera(bundle, scale)
        plate = cv2.resize(plate, (camera.width, camera.height), interpolation=cv2.INTER_LINEAR)
    records = binding_records(bundle.group, bundle.bind_vertices, bundle.bind_weights, bundle.follow)
    arrays = scene_arrays(bundle.cloud, camera, bundle.canonical_means, bundle.canonical_quats, records, plate)
    m = bundle.manifest
    meta = {"name": m.get("name", bundle.root.name), "bundle_format_version": m.get("format_version"),
            "fps": bundle.fps, "lookahead": bundle.lookahead, "width": camera.width, "height": camera.height,
            "num_gaussians": len(bundle.cloud), "sh_degree": bundle.cloud.sh_degree,
            "num_vertices": bundle.num_vertices, "reference_pose": np.asarray(bundle.reference_pose).tolist()}
    return meta, arrays


def scene_camera(bundle, scale: int = 1):
    """The camera bundle_scene renders with (the bundle's, or scaled)."""
    c = bundle.camera
    return c if scale == 1 else c.with_size(c.width * scale, c.height * scale)


def encode_avatar(meta: dict, arrays: dict[str, np.ndarray], bin_name: str = "avatar.bin") -> tuple[bytes, bytes]:
    """-> (avatar.json bytes, avatar.bin bytes): the arrays one after another, each at a 16-byte
    offset, little-endian, listed with their dtype and shape; the bin's size and sha256."""
    parts, index, offset = [], {}, 0
    for name, a in arrays.items():
        a = np.ascontiguousarray(a)
        if a.dtype.str not in ("<f4", "<u4", "|u1"):
            raise ValueError(f"{name}: dtype {a.dtype} is not float32, uint32 or uint8")
        index[name] = {"offset": offset, "dtype": {"<f4": "float32", "<u4": "uint32", "|u1": "uint8"}[a.dtype.str],
                       "shape": list(a.shape)}
        data = a.tobytes()
        pad = -len(data) % 16
        parts.append(data + b"\0" * pad)
        offset += len(data) + pad
    blob = b"".join(parts)
    doc = {"kind": WEB_AVATAR_KIND, "version": WEB_AVATAR_VERSION, **meta, "bin": bin_name, "bytes": len(blob),
           "sha256": hashlib.sha256(blob).hexdigest(), "arrays": index}
    return json.dumps(doc, indent=1).encode(), blob


def decode_avatar(doc_bytes: bytes, blob: bytes) -> tuple[dict, dict[str, np.ndarray]]:
    """The inverse of encode_avatar (for tests and tools); FormatError when it does not fit."""
    doc = json.loads(doc_bytes)
    if doc.get("kind") != WEB_AVATAR_KIND or doc.get("version") != WEB_AVATAR_VERSION:
        raise FormatError(f"not a {WEB_AVATAR_KIND} version {WEB_AVATAR_VERSION}: kind {doc.get('kind')!r}, "
                          f"version {doc.get('version')!r}")
    if len(blob) != doc["bytes"] or hashlib.sha256(blob).hexdigest() != doc["sha256"]:
        raise FormatError(f"{doc['bin']}: {len(blob)} bytes, its size or sha256 differs from avatar.json")
    arrays = {}
    for name, e in doc["arrays"].items():
        dtype = np.dtype({"float32": "<f4", "uint32": "<u4", "uint8": "u1"}[e["dtype"]])
        count = int(np.prod(e["shape"])) if e["shape"] else 1
        arrays[name] = np.frombuffer(blob, dtype, count, e["offset"]).reshape(e["shape"])
    meta = {k: v for k, v in doc.items() if k not in ("arrays",)}
    return meta, arrays
