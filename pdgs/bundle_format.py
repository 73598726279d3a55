"""The avatar bundle format (docs/bundle-format.md), in one place for its writer (pdgs-export,
pdgs.trainer.export) and its reader (pdgs-play, pdgs.player.bundle): the format version, the
files, the manifest `bundle.json` and the checks a reader makes before trusting a bundle.

Torch-free and light: only the standard library, the feature definition's version and the phone
vocabulary."""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

from pdgs.checksum import sha256_file
from pdgs.errors import FormatError, PdgsError
from pdgs.features.mel import FEATURE_VERSION
from pdgs.phonemes.vocab import PHONES, VOCAB_VERSION

FORMAT_VERSION = 1
KIND = "pdgs-bundle"
MANIFEST = "bundle.json"
FILES = ("avatar.ply", "binding.npz", "motion.onnx", "tracks.npz", "background.png")
# Keys every manifest has besides format_version, kind and files (docs/bundle-format.md).
REQUIRED = ("fps", "camera", "reference_pose", "num_gaussians", "num_vertices", "motion", "features", "phonemes")


def is_bundle(path: str | os.PathLike) -> bool:
    p = Path(path)
    return p.is_dir() and (p / MANIFEST).is_file()


def file_entries(root: str | os.PathLike) -> dict[str, dict]:
    """{name: {"bytes", "sha256"}} of the format's files in `root` (each must exist)."""
    root = Path(root)
    out = {}
    for name in FILES:
        path = root / name
        if not path.is_file():
            raise PdgsError(f"{path}: the bundle file was not written")
        out[name] = {"bytes": path.stat().st_size, "sha256": sha256_file(path)}
    return out


def build_manifest(root: str | os.PathLike, **fields) -> dict:
    """The manifest of the files already in `root` plus `fields` (every key of REQUIRED, and any
    other documented key: name, created, sh_degree, training, ...), checked as a reader would."""
    manifest = {"format_version": FORMAT_VERSION, "kind": KIND, **fields, "files": file_entries(root)}
    check_manifest(manifest, Path(root) / MANIFEST)
    return manifest


def write_manifest(root: str | os.PathLike, manifest: dict) -> Path:
    """Write `manifest` as root/bundle.json (atomically; the export writes it last)."""
    from pdgs.atomic import atomic_write_text

    path = Path(root) / MANIFEST
    atomic_write_text(path, json.dumps(manifest, indent=2, allow_nan=False) + "\n")
    return path


def read_manifest(root: str | os.PathLike) -> dict:
    """Parse and check root/bundle.json; PdgsError / FormatError (one line naming the file) otherwise."""
    root = Path(root)
    path = root / MANIFEST
    if not root.is_dir():
        raise PdgsError(f"{root}: bundle folder not found")
    if not path.is_file():
        raise FormatError(f"{root}: no {MANIFEST} (not a bundle, or its export did not finish)")
    try:
        manifest = json.loads(path.read_text())
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise FormatError(f"{path}: not valid JSON ({exc})") from None
    check_manifest(manifest, path)
    return manifest


def check_manifest(manifest, path: str | os.PathLike = MANIFEST) -> None:
    """The checks a reader makes on a parsed manifest: kind, format version, required keys, and that
    the bundle's motion model was trained on this code's feature definition and phone vocabulary."""
    if not isinstance(manifest, dict) or manifest.get("kind") != KIND:
        raise FormatError(f"{path}: kind is not {KIND!r}")
    if manifest.get("format_version") != FORMAT_VERSION:
        raise FormatError(f"{path}: format_version {manifest.get('format_version')!r} is not supported "
                          f"(this version of PD-GS reads {FORMAT_VERSION})")
    for key in (*REQUIRED, "files"):
        if key not in manifest:
            raise FormatError(f"{path}: missing {key!r}")
    fps = manifest["fps"]
    if not (isinstance(fps, int | float) and math.isfinite(fps) and fps > 0):
        raise FormatError(f"{path}: fps must be a positive number, got {fps!r}")
    # The motion model was trained on one feature definition and one phone vocabulary: another
    # one would play garbage, so both are refused with the versions named.
    features = manifest["features"] if isinstance(manifest["features"], dict) else {}
    got = features.get("feature_version")
    if got != FEATURE_VERSION:
        raise FormatError(f"{path}: audio features version {got!r}, this version of PD-GS computes "
                          f"{FEATURE_VERSION} (re-export the bundle)")
    phonemes = manifest["phonemes"] if isinstance(manifest["phonemes"], dict) else {}
    vocab = phonemes.get("vocab_version")
    if vocab != VOCAB_VERSION or list(phonemes.get("phones", PHONES)) != list(PHONES):
        raise FormatError(f"{path}: phoneme vocabulary version {vocab!r}, this version of PD-GS uses "
                          f"{VOCAB_VERSION} (re-export the bundle)")
    motion = manifest["motion"]
    rf = motion.get("receptive_field") if isinstance(motion, dict) else None
    if not (isinstance(rf, int) and not isinstance(rf, bool) and rf >= 1):
        raise FormatError(f"{path}: motion.receptive_field must be a positive whole number of frames, got {rf!r}")
    for key in ("lookahead", "history", "phoneme_lookahead"):  # optional (bundles before live playback)
        v = motion.get(key, motion.get("lookahead", rf // 2) if key == "phoneme_lookahead" else rf // 2)
        if not (isinstance(v, int) and not isinstance(v, bool) and 0 <= v < rf):
            raise FormatError(f"{path}: motion.{key} must be a whole number of frames in [0, {rf}), got {v!r}")
    if motion.get("phoneme_lookahead", 0) > motion.get("lookahead", rf // 2):
        raise FormatError(f"{path}: motion.phoneme_lookahead must not exceed motion.lookahead")
    if not isinstance(manifest["files"], dict):
        raise FormatError(f"{path}: 'files' must be an object")


def verify_files(root: str | os.PathLike, manifest: dict) -> None:
    """Every file the format needs exists with the manifest's size and sha256 (one line naming it)."""
    root = Path(root)
    files = manifest["files"]
    for name in FILES:
        path = root / name
        entry = files.get(name)
        if not isinstance(entry, dict):
            raise FormatError(f"{root / MANIFEST}: {name} is not listed in 'files'")
        if not path.is_file():
            raise FormatError(f"{path}: missing bundle file")
        size = path.stat().st_size
        if size != entry.get("bytes"):
            raise FormatError(f"{path}: {size} bytes, the manifest says {entry.get('bytes')} (altered or truncated)")
        if sha256_file(path) != entry.get("sha256"):
            raise FormatError(f"{path}: sha256 differs from the manifest (altered file)")
