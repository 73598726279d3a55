"""pdgs.bundle_format, the one definition of the bundle that export writes and the player reads:
the manifest round trip, and one clear refusal for each thing a reader checks."""

from __future__ import annotations

import json

import pytest

from pdgs import bundle_format as bf
from pdgs.errors import FormatError, PdgsError
from pdgs.features import FEATURE_VERSION, feature_info
from pdgs.phonemes import PHONES, VOCAB_VERSION


def _fields() -> dict:
    return {
        "name": "test", "created": "2026-12-15T00:00:00Z", "fps": 25,
        "camera": {"width": 8, "height": 8, "fx": 10.0, "fy": 10.0, "cx": 3.5, "cy": 3.5},
        "reference_pose": [[1.0, 0, 0, 0], [0, 1.0, 0, 0], [0, 0, 1.0, 0.8], [0, 0, 0, 1.0]],
        "num_gaussians": 3, "sh_degree": 0, "num_vertices": 5,
        "motion": {"fusion": "gated", "receptive_field": 31, "opset": 17},
        "features": feature_info(), "phonemes": {"vocab_version": VOCAB_VERSION, "phones": list(PHONES)},
    }


@pytest.fixture()
def root(tmp_path):
    for i, name in enumerate(bf.FILES):
        (tmp_path / name).write_bytes(bytes([i]) * (10 + i))
    return tmp_path


def test_manifest_round_trip(root):
    manifest = bf.build_manifest(root, **_fields())
    assert manifest["format_version"] == bf.FORMAT_VERSION and manifest["kind"] == bf.KIND
    assert set(manifest["files"]) == set(bf.FILES)
    assert manifest["files"]["motion.onnx"]["bytes"] == 10 + bf.FILES.index("motion.onnx")
    path = bf.write_manifest(root, manifest)
    assert path == root / bf.MANIFEST and bf.is_bundle(root)
    assert bf.read_manifest(root) == manifest
    bf.verify_files(root, manifest)  # no exception: every file as listed


def test_build_refuses_a_missing_file_and_missing_keys(root):
    (root / "tracks.npz").unlink()
    with pytest.raises(PdgsError, match="tracks.npz: the bundle file was not written"):
        bf.build_manifest(root, **_fields())
    (root / "tracks.npz").write_bytes(b"x")
    fields = _fields()
    del fields["phonemes"]
    with pytest.raises(FormatError, match="missing 'phonemes'"):
        bf.build_manifest(root, **fields)


def _written(root, **changes):
    manifest = bf.build_manifest(root, **_fields())
    for key, value in changes.items():
        if value is None:
            del manifest[key]
        else:
            manifest[key] = value
    (root / bf.MANIFEST).write_text(json.dumps(manifest))
    return manifest


@pytest.mark.parametrize("changes, message", [
    ({"phonemes": {"vocab_version": VOCAB_VERSION + 1, "phones": list(PHONES)}},
     f"phoneme vocabulary version {VOCAB_VERSION + 1}, this version of PD-GS uses {VOCAB_VERSION}"),
    ({"phonemes": {"vocab_version": VOCAB_VERSION, "phones": list(PHONES[::-1])}},
     "phoneme vocabulary version"),
    ({"features": {**feature_info(), "feature_version": FEATURE_VERSION + 1}},
     f"audio features version {FEATURE_VERSION + 1}"),
    ({"format_version": 99}, "format_version 99 is not supported"),
    ({"kind": "something"}, "kind is not 'pdgs-bundle'"),
    ({"fps": 0}, "fps must be a positive number"),
    ({"motion": {"fusion": "gated"}}, "motion.receptive_field must be a positive whole number"),
    ({"num_vertices": None}, "missing 'num_vertices'"),
])
def test_reader_refuses_in_one_line(root, changes, message):
    _written(root, **changes)
    with pytest.raises(FormatError, match=message) as info:
        bf.read_manifest(root)
    assert "\n" not in str(info.value) and str(root / bf.MANIFEST) in str(info.value)


def test_verify_names_the_altered_file(root):
    manifest = _written(root)
    (root / "avatar.ply").write_bytes(b"\x07" * 10)  # same size, other content
    with pytest.raises(FormatError, match="avatar.ply: sha256 differs"):
        bf.verify_files(root, manifest)
    (root / "binding.npz").write_bytes(b"")
    with pytest.raises(FormatError, match="binding.npz: 0 bytes"):
        bf.verify_files(root, {**manifest, "files": {**manifest["files"], "avatar.ply": {
            "bytes": 10, "sha256": bf.sha256_file(root / "avatar.ply")}}})


def test_not_a_bundle(tmp_path):
    with pytest.raises(PdgsError, match="bundle folder not found"):
        bf.read_manifest(tmp_path / "nothing")
    with pytest.raises(FormatError, match="no bundle.json"):
        bf.read_manifest(tmp_path)
    (tmp_path / bf.MANIFEST).write_text("{")
    with pytest.raises(FormatError, match="not valid JSON"):
        bf.read_manifest(tmp_path)


@pytest.mark.parametrize("name", ["obama", "andrew", "cnn_anchor", "obama_live"])
def test_the_shipped_bundles_pass_the_checks(name):
    """obama_live is the live one (`pdgs-train --live`): the motion model waits 4 frames of audio
    and 2 of phonemes."""
    from media import REPO

    manifest = bf.read_manifest(REPO / "exported_models" / name)
    bf.verify_files(REPO / "exported_models" / name, manifest)
    assert manifest["motion"]["receptive_field"] == 31
    if name == "obama_live":
        assert (manifest["motion"]["lookahead"], manifest["motion"]["phoneme_lookahead"]) == (4, 2)
