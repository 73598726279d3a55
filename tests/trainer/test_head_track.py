"""The head pose refined by the similarity of its render onto the real frame (trainer/head_track.py)."""

from __future__ import annotations

import numpy as np

from pdgs.trainer import head_track

K = np.array([[300.0, 0.0, 128.0], [0.0, 300.0, 128.0], [0.0, 0.0, 1.0]])


def _rot(axis: int, angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    i, j = [a for a in range(3) if a != axis]
    r = np.eye(3)
    r[i, i], r[i, j], r[j, i], r[j, j] = c, -s, s, c
    return r


def _pose() -> np.ndarray:
    p = np.eye(4)
    p[:3, :3] = _rot(1, 0.2) @ _rot(0, -0.1)
    p[:3, 3] = [0.03, -0.02, 0.9]
    return p


def _pixels(pose, points):
    x = points @ pose[:3, :3].T + pose[:3, 3]
    return (x @ K.T)[:, :2] / x[:, 2:]


def _similarity_warp(scale, angle, shift, about):
    """(W [2, 3], M [2, 3]): M = s Rot(angle) about `about`, then `shift`; W = M^-1, the warp
    (real(x) = rendered(W x)) whose correction moves the render by M."""
    c, s = np.cos(angle), np.sin(angle)
    lin = scale * np.array([[c, -s], [s, c]])
    m = np.vstack([np.hstack([lin, (about + shift - lin @ about)[:, None]]), [0, 0, 1]])
    return np.linalg.inv(m)[:2], m[:2]


def test_the_corrected_pose_moves_the_head_by_the_similarity_and_stays_rigid():
    """Points of a 20 cm head at 0.9 m: the corrected pose takes each one's pixel where the
    similarity M = W^-1 takes it, to 8 % of the correction's mean size (the head's depth: the
    centre exactly), and R stays a rotation."""
    rng = np.random.default_rng(0)
    centre = np.array([0.0, 0.01, 0.02])
    points = centre + rng.uniform(-0.1, 0.1, (200, 3)) * [1, 1, 0.3]
    pose = _pose()
    about = _pixels(pose, centre[None])[0]
    w, m = _similarity_warp(1.02, 0.03, np.array([1.5, -0.8]), about)
    new = head_track.corrected_pose(pose, w, K, centre)
    np.testing.assert_allclose(new[:3, :3] @ new[:3, :3].T, np.eye(3), atol=1e-12)
    assert np.isclose(np.linalg.det(new[:3, :3]), 1.0)
    before = _pixels(pose, points)
    want = before @ m[:, :2].T + m[:, 2]
    got = _pixels(new, points)
    size = np.linalg.norm(want - before, axis=1).mean()
    assert size > 1.0  # the correction is a real one ...
    assert np.abs(got - want).max() < 0.08 * size  # ... and the head lands where the similarity says
    np.testing.assert_allclose(_pixels(new, centre[None])[0], m @ [*about, 1.0], atol=1e-9)  # the centre exactly


def test_the_identity_warp_leaves_the_pose_and_an_affine_is_reduced_to_its_similarity():
    pose = _pose()
    np.testing.assert_allclose(head_track.corrected_pose(pose, np.eye(2, 3), K, np.zeros(3)), pose, atol=1e-12)
    s, phi = head_track.similarity_of(np.linalg.inv([[1.05, -0.02, 3.0], [0.02, 0.95, 1.0], [0, 0, 1]])[:2])
    assert np.isclose(s, np.hypot(1.0, 0.02), atol=1e-9) and np.isclose(phi, np.arctan2(0.02, 1.0), atol=1e-9)
    assert head_track.centre_shift(np.eye(2, 3), 256) == 0.0


def test_the_head_region_is_the_person_above_the_chin_row_with_its_outline_and_above_the_nose():
    size = 128
    person = np.zeros((size, size), np.uint8)
    person[20:, 30:98] = 255  # head and shoulders as one block
    face = np.zeros_like(person)
    face[30:80, 40:88] = 255
    m = head_track.head_mask(person, face, y0=85) > 0
    assert m[25, 64] and m[60, 64]  # the hair above the face, the face
    assert m[18, 64]  # the outline: a row of plate above the head
    assert not m[120, 35] and not m[120, 64]  # the shoulders below the chin row (the torso's own pass)
    assert not m[5, 5]
    cut = head_track.head_mask(person, face, y0=85, nose_row=55.4) > 0  # the mouth and jaw: no pose there
    assert cut[25, 64] and cut[55, 64] and not cut[56, 64] and not cut[70, 64]
    assert np.array_equal(cut[:56], m[:56])
