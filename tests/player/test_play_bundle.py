"""The player's bundle reader: files verified against the manifest with one line naming the file,
and the canonical head-space values that pose back to the PLY at the reference pose."""

from __future__ import annotations

import hashlib
import json
import shutil

import numpy as np
import pytest

from pdgs.errors import FormatError
from pdgs.player.bundle import load_bundle
from pdgs.player.motion import ping_pong, playback_tracks
from pdgs.player.posing import pose_gaussians, quat_from_rotmat, quat_multiply


@pytest.fixture()
def bundle_copy(tiny_bundle, tmp_path):
    dst = tmp_path / "bundle"
    shutil.copytree(tiny_bundle[1], dst)
    return dst


def _rewrite_manifest(root, **changes):
    path = root / "bundle.json"
    manifest = json.loads(path.read_text())
    manifest.update(changes)
    path.write_text(json.dumps(manifest))


def test_loads_and_poses_back_to_the_ply_at_the_reference_pose(tiny_bundle):
    b = load_bundle(tiny_bundle[1])
    n = b.manifest["num_gaussians"]
    assert b.canonical_means.shape == (n, 3) and b.canonical_quats.shape == (n, 4)
    assert b.background.shape == (b.camera.height, b.camera.width, 3)
    means, quats = pose_gaussians(b.canonical_means, b.canonical_quats, b.group, b.bind_vertices, b.bind_weights,
                                  None, b.reference_pose)
    np.testing.assert_allclose(means, b.cloud.means, atol=2e-6)
    # Quaternions are equal up to sign (the same rotation).
    dots = np.abs(np.sum(quats * b.cloud.quats, 1)) / np.linalg.norm(b.cloud.quats, axis=1) ** 2
    np.testing.assert_allclose(dots, 1.0, atol=1e-5)


def test_quaternion_of_a_rotation_rotates_like_it():
    rng = np.random.default_rng(0)
    for _ in range(20):
        q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        q *= np.sign(np.linalg.det(q))
        v = rng.normal(size=3)
        quat = quat_from_rotmat(q)
        rotated = quat_multiply(quat_multiply(quat, np.r_[0, v]), quat * [1, -1, -1, -1])[1:]
        np.testing.assert_allclose(rotated, q @ v, atol=1e-12)


@pytest.mark.parametrize("name", ["avatar.ply", "binding.npz", "motion.onnx", "tracks.npz", "background.png"])
def test_missing_file_is_named(bundle_copy, name):
    (bundle_copy / name).unlink()
    with pytest.raises(FormatError, match=f"{name}: missing bundle file"):
        load_bundle(bundle_copy)


def test_altered_file_fails_its_checksum(bundle_copy):
    path = bundle_copy / "tracks.npz"
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0xFF
    path.write_bytes(bytes(data))
    with pytest.raises(FormatError, match="tracks.npz: sha256 differs"):
        load_bundle(bundle_copy)


def test_truncated_file_fails_its_size(bundle_copy):
    path = bundle_copy / "motion.onnx"
    path.write_bytes(path.read_bytes()[:-10])
    with pytest.raises(FormatError, match="motion.onnx: .* bytes"):
        load_bundle(bundle_copy)


def test_other_format_version_is_refused(bundle_copy):
    _rewrite_manifest(bundle_copy, format_version=2)
    with pytest.raises(FormatError, match="format_version 2 is not supported"):
        load_bundle(bundle_copy)


def test_unreadable_ply_with_a_matching_checksum(bundle_copy):
    path = bundle_copy / "avatar.ply"
    path.write_bytes(b"ply\nformat nonsense\n")
    manifest = json.loads((bundle_copy / "bundle.json").read_text())
    manifest["files"]["avatar.ply"] = {"bytes": path.stat().st_size,
                                       "sha256": hashlib.sha256(path.read_bytes()).hexdigest()}
    (bundle_copy / "bundle.json").write_text(json.dumps(manifest))
    with pytest.raises(FormatError, match="avatar.ply"):
        load_bundle(bundle_copy)


def _rewrite_npz(root, name, **arrays) -> None:
    """root/name (an npz) with `arrays` changed (None: removed), its checksum in the manifest to match."""
    path = root / name
    with np.load(path) as z:
        data = {k: z[k] for k in z}
    for k, v in arrays.items():
        data.pop(k, None) if v is None else data.__setitem__(k, v)
    np.savez(path, **data)
    manifest = json.loads((root / "bundle.json").read_text())
    manifest["files"][name] = {"bytes": path.stat().st_size,
                                        "sha256": hashlib.sha256(path.read_bytes()).hexdigest()}
    (root / "bundle.json").write_text(json.dumps(manifest))


def test_follow_weights_are_optional_and_checked(bundle_copy):
    """binding.npz's `follow` (issue 11, the torso following the head): a bundle of before has none
    (nothing follows); values outside [0, 1] are refused."""
    b = load_bundle(bundle_copy)
    assert b.follow.shape == b.group.shape and np.all(b.follow[b.group != 0] == 0)
    _rewrite_npz(bundle_copy, "binding.npz", follow=None)
    assert np.all(load_bundle(bundle_copy).follow == 0)
    _rewrite_npz(bundle_copy, "binding.npz", follow=np.full(len(b.group), 1.5, np.float32))
    with pytest.raises(FormatError, match="follow must be"):
        load_bundle(bundle_copy)


def test_a_torso_pose_array_is_ignored_when_zero_and_refused_otherwise(bundle_copy):
    """binding.npz's `torso_pose` (a torso pose field, tried and taken out): the exporter no longer
    writes one; all zeros, it is ignored and the bundle plays as without; any other value (a NaN
    too) is refused with one line, since the player no longer moves the collar by it."""
    b = load_bundle(bundle_copy)
    n = len(b.group)
    field = np.zeros((n, 3, 3), np.float32)
    _rewrite_npz(bundle_copy, "binding.npz", torso_pose=field)
    zero = load_bundle(bundle_copy)
    assert not hasattr(zero, "torso_pose")
    np.testing.assert_array_equal(zero.canonical_means, b.canonical_means)
    np.testing.assert_array_equal(zero.follow, b.follow)
    for value in (0.05, np.nan):
        field[b.group == 0, 0, 1] = value
        _rewrite_npz(bundle_copy, "binding.npz", torso_pose=field)
        with pytest.raises(FormatError, match="torso_pose is nonzero; the torso pose field is no longer supported"):
            load_bundle(bundle_copy)


def test_the_torso_motion_is_optional_checked_and_played_with_the_head_poses(bundle_copy):
    """tracks.npz's `torso_motion` [T, 3, 4] (trainer/torso.py, [A | s] per frame): the exporter
    writes it (the tiny run tracks the torso); a bundle of before has `torso_shift` [T, 3] (a
    translation: [I | s]) or neither (the identity, the torso still); a wrong shape or a non-finite
    value is refused; playback gives it on the frames of the head poses, the identity in the still mode."""
    from pdgs.player.motion import playback_torso

    b = load_bundle(bundle_copy)
    t = len(b.head_pose)
    with np.load(bundle_copy / "tracks.npz") as z:
        assert "torso_motion" in z and "torso_shift" not in z
    assert b.torso_motion.shape == (t, 3, 4)
    identity = np.tile(np.eye(3, 4, dtype=np.float32), (t, 1, 1))
    motion = identity + np.random.default_rng(1).normal(0, 0.01, (t, 3, 4)).astype(np.float32)
    _rewrite_npz(bundle_copy, "tracks.npz", torso_motion=motion)
    b = load_bundle(bundle_copy)
    first = b.train_frames[0]
    np.testing.assert_array_equal(playback_torso(b, 5, "loop"), motion[first:first + 5])
    np.testing.assert_array_equal(playback_torso(b, 5, "still"), identity[:5])
    shift = motion[:, :, 3]
    _rewrite_npz(bundle_copy, "tracks.npz", torso_motion=None, torso_shift=shift)
    old = identity.copy()
    old[:, :, 3] = shift
    np.testing.assert_array_equal(load_bundle(bundle_copy).torso_motion, old)
    _rewrite_npz(bundle_copy, "tracks.npz", torso_shift=None)
    np.testing.assert_array_equal(load_bundle(bundle_copy).torso_motion, identity)
    for key, bad in (("torso_shift", shift[:-1]), ("torso_motion", motion[:, :2]),
                     ("torso_motion", np.full_like(motion, np.nan))):
        _rewrite_npz(bundle_copy, "tracks.npz", **{key: bad})
        with pytest.raises(FormatError, match=f"{key} must be"):
            load_bundle(bundle_copy)
        _rewrite_npz(bundle_copy, "tracks.npz", **{key: None})


def test_rest_face_mask_and_blink_shape_are_optional_and_checked(bundle_copy):
    """tracks.npz's `rest_face` [V, 3], `rest_mask` [V] (pdgs.pauses), `blink_shape` [V, 3],
    `blink_mean` [], `motion_gain` [V] and `motion_mean` [V, 3]: read as written; a bundle of before
    has none (every vertex rests at the closed neutral: zeros, ones; no blink shape: zeros, 0; the
    model's motion whole: ones, zeros); bad ones are refused."""
    b = load_bundle(bundle_copy)
    v = b.num_vertices
    face = np.random.default_rng(0).normal(0, 1e-3, (v, 3)).astype(np.float32)
    mask = np.linspace(0, 1, v, dtype=np.float32)
    _rewrite_npz(bundle_copy, "tracks.npz", rest_face=face, rest_mask=mask)
    b = load_bundle(bundle_copy)
    np.testing.assert_array_equal(b.rest_face, face)
    np.testing.assert_array_equal(b.rest_mask, mask)
    _rewrite_npz(bundle_copy, "tracks.npz", rest_face=None, rest_mask=None)
    b = load_bundle(bundle_copy)
    assert np.all(b.rest_face == 0) and b.rest_face.shape == (v, 3) and np.all(b.rest_mask == 1)
    _rewrite_npz(bundle_copy, "tracks.npz", blink_shape=face, blink_mean=np.float32(0.25))
    b = load_bundle(bundle_copy)
    np.testing.assert_array_equal(b.blink_shape, face)
    assert b.blink_mean == 0.25
    _rewrite_npz(bundle_copy, "tracks.npz", blink_shape=None, blink_mean=None)
    b = load_bundle(bundle_copy)
    assert np.all(b.blink_shape == 0) and b.blink_mean == 0  # a bundle of before: the model's blinks
    _rewrite_npz(bundle_copy, "tracks.npz", motion_gain=mask, motion_mean=face)
    b = load_bundle(bundle_copy)
    np.testing.assert_array_equal(b.motion_gain, mask)
    np.testing.assert_array_equal(b.motion_mean, face)
    _rewrite_npz(bundle_copy, "tracks.npz", motion_gain=None, motion_mean=None)
    b = load_bundle(bundle_copy)
    assert np.all(b.motion_gain == 1) and np.all(b.motion_mean == 0)  # a bundle of before: the model's motion whole
    for arrays, says in (({"rest_face": face[:-1]}, "rest_face must be"),
                         ({"blink_shape": face[:, :2]}, "blink_shape must be"),
                         ({"blink_mean": np.float32([0.2, 0.3])}, "blink_mean must be"),
                         ({"rest_face": np.full((v, 3), np.nan, np.float32)}, "rest_face must be"),
                         ({"rest_mask": mask * 2}, "rest_mask must be"),
                         ({"motion_gain": mask - 0.5}, "motion_gain must be"),
                         ({"motion_gain": mask[:-1]}, "motion_gain must be"),
                         ({"motion_mean": face[:, :1]}, "motion_mean must be")):
        _rewrite_npz(bundle_copy, "tracks.npz", **arrays)
        with pytest.raises(FormatError, match=says):
            load_bundle(bundle_copy)
        _rewrite_npz(bundle_copy, "tracks.npz", rest_face=None, rest_mask=None, blink_shape=None, blink_mean=None,
                     motion_gain=None, motion_mean=None)


def test_the_silence_face_is_optional_and_checked(bundle_copy):
    """tracks.npz's `silence_face` [V, 3] (pdgs.pauses): read as written; None when absent (a bundle
    of before, or a speaker without silences of a second in the training video); a bad one refused."""
    b = load_bundle(bundle_copy)
    v = b.num_vertices
    face = np.random.default_rng(3).normal(0, 1e-3, (v, 3)).astype(np.float32)
    _rewrite_npz(bundle_copy, "tracks.npz", silence_face=face)
    np.testing.assert_array_equal(load_bundle(bundle_copy).silence_face, face)
    for bad in (face[:-1], np.full((v, 3), np.inf, np.float32)):
        _rewrite_npz(bundle_copy, "tracks.npz", silence_face=bad)
        with pytest.raises(FormatError, match="silence_face must be"):
            load_bundle(bundle_copy)
    _rewrite_npz(bundle_copy, "tracks.npz", silence_face=None)
    assert load_bundle(bundle_copy).silence_face is None


def test_not_a_bundle(tmp_path):
    with pytest.raises(FormatError, match="no bundle.json"):
        load_bundle(tmp_path)


def test_ping_pong_loops_without_a_jump():
    idx = ping_pong(40, 3, 10)
    assert idx[:8].tolist() == [3, 4, 5, 6, 7, 8, 9, 8]
    assert np.abs(np.diff(idx)).max() == 1 and idx.min() == 3 and idx.max() == 9
    assert ping_pong(5, 4, 5).tolist() == [4] * 5


def test_still_pose_is_the_reference_with_open_eyes(tiny_bundle):
    b = load_bundle(tiny_bundle[1])
    poses, blink = playback_tracks(b, 7, "still")
    assert poses.shape == (7, 4, 4) and np.all(poses == b.reference_pose) and np.all(blink == 0)
    poses, blink = playback_tracks(b, 7, "loop")
    first = b.train_frames[0]
    np.testing.assert_array_equal(poses, b.head_pose[first:first + 7])


def test_player_refuses_another_phoneme_vocabulary_in_one_line(tmp_path, capsys):
    """A bundle trained on another phone vocabulary would move the lips to the wrong phones."""
    from pdgs.phonemes import VOCAB_VERSION
    from pdgs.player.cli import main

    from media import REPO

    root = tmp_path / "obama"
    shutil.copytree(REPO / "exported_models" / "obama", root)
    manifest = json.loads((root / "bundle.json").read_text())
    _rewrite_manifest(root, phonemes={**manifest["phonemes"], "vocab_version": VOCAB_VERSION + 1})
    code = main([str(root), "--audio", str(REPO / "exported_models" / "speech" / "demo.wav"),
                 "--out", str(tmp_path / "x.mp4")])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and not (tmp_path / "x.mp4").exists()
    assert f"phoneme vocabulary version {VOCAB_VERSION + 1}, this version of PD-GS uses {VOCAB_VERSION}" in err
