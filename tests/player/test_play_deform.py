"""The GPU deform stage (shaders/deform.wgsl) against its numpy reference and the trainer's
Avatar.posed, and the renderer's pre-pass hook (same submit, own timing stage)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from pdgs.camera import Camera
from pdgs.gaussians import GaussianCloud
from pdgs.player.gpu.context import adapter_available
from pdgs.player.posing import canonical_head_space, pose_gaussians, quat_from_rotmat

pytestmark = pytest.mark.skipif(not adapter_available(), reason="no wgpu adapter (install mesa-vulkan-drivers)")


def _gpu_posed(cloud, canon_means, canon_quats, group, verts, weights, v, deform, pose, timing=False,
               follow=None, ref_pose=None, torso=None):
    """-> posed means [N, 3], quats [N, 4] read back from the renderer's buffers, and the timings."""
    from pdgs.player.gpu.context import get_device
    from pdgs.player.gpu.deform import GpuDeformer
    from pdgs.player.gpu.renderer import GpuRenderer

    dev = get_device()
    r = GpuRenderer(dev, timing=timing)
    r.set_scene(cloud)
    d = GpuDeformer(r, canon_means, canon_quats, group, verts, weights, v, follow, ref_pose)
    d.set_frame(deform, pose, torso)
    result = r.render(Camera(32, 32, 30.0, 30.0, 16.0, 16.0))
    n = len(cloud)
    b = r.scene_buffers
    means = np.frombuffer(dev.queue.read_buffer(b["means"]), np.float32)[: 4 * n].reshape(n, 4)
    quats = np.frombuffer(dev.queue.read_buffer(b["quats"]), np.float32)[: 4 * n].reshape(n, 4)
    return means[:, :3], quats, result.timings_ms


def _random_pose(rng) -> np.ndarray:
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    q *= np.sign(np.linalg.det(q))
    pose = np.eye(4)
    pose[:3, :3] = q
    pose[:3, 3] = rng.normal(0, 0.1, 3) + [0, 0, 1.0]
    return pose


@pytest.mark.parametrize("follows, torso", [(False, False), (True, False), (True, True), (False, True)])
def test_deform_matches_the_numpy_reference(follows, torso):
    """With follow weights the static Gaussians move part of the way the head moved (shaders/
    deform.wgsl's follow branch); without, they stay bit for bit; with the torso's motion s they move
    by (1 - follow) s besides."""
    rng = np.random.default_rng(3)
    n, v = 1000, 50
    means = rng.normal(0, 0.1, (n, 3)) + [0, 0, 1.0]
    quats = rng.normal(size=(n, 4))
    group = rng.integers(0, 3, n).astype(np.uint8)
    verts = rng.integers(0, v, (n, 3)).astype(np.int32)
    weights = rng.dirichlet(np.ones(3), n).astype(np.float32) * (group == 2)[:, None]
    cloud = GaussianCloud(means, np.full((n, 3), -4.0), quats, np.zeros(n), np.zeros((n, 1, 3)))
    ref_pose = _random_pose(rng)
    canon_means, canon_quats = canonical_head_space(cloud.means, cloud.quats, group, ref_pose)
    deform = rng.normal(0, 0.01, (v, 3)).astype(np.float32)
    pose = _random_pose(rng)
    follow = (rng.uniform(0, 1, n) * (rng.uniform(size=n) < 0.7)).astype(np.float32) if follows else None
    shift = None
    if torso:  # an affine [A | s]: a little scale and shear besides the translation
        shift = np.eye(3, 4) + np.array([[0.02, -0.01, 0.0, 0.03], [0.01, -0.03, 0.0, -0.02], [0.0, 0.0, 0.0, 0.01]])
    got_m, got_q, _ = _gpu_posed(cloud, canon_means, canon_quats, group, verts, weights, v, deform, pose,
                                 follow=follow, ref_pose=ref_pose, torso=shift)
    want_m, want_q = pose_gaussians(canon_means, canon_quats, group, verts, weights, deform, pose, follow, ref_pose,
                                    shift)
    np.testing.assert_allclose(got_m, want_m, atol=2e-6)
    np.testing.assert_allclose(got_q, want_q, atol=2e-6)
    static = group == 0
    if torso:  # the torso's motion moves what does not follow the head: (1 - f) (A x + s - x)
        keep = 1.0 - (np.zeros(n) if follow is None else follow)
        without, _ = pose_gaussians(canon_means, canon_quats, group, verts, weights, deform, pose, follow, ref_pose)
        x = canon_means[static].astype(np.float64)
        np.testing.assert_allclose(got_m[static] - without[static],
                                   keep[static, None] * (x @ shift[:, :3].T + shift[:, 3] - x), atol=2e-6)
        np.testing.assert_allclose(got_m[~static], without[~static], atol=2e-6)  # GPU vs numpy rounding
        return
    if not follows:
        np.testing.assert_array_equal(got_m[static], cloud.means[static])
    else:  # a follow of 1 moves as the head does, 0 stays
        whole, still = static & (follow > 0.999), static & (follow == 0)
        np.testing.assert_array_equal(got_m[still], cloud.means[still])
        rel = pose @ np.linalg.inv(ref_pose)
        np.testing.assert_allclose(got_m[whole], (cloud.means[whole] @ rel[:3, :3].T + rel[:3, 3]), atol=2e-3)
        assert np.abs(got_m[static & (follow > 0.5)] - cloud.means[static & (follow > 0.5)]).max() > 0.01


def test_deform_matches_the_trainers_avatar_posed(tiny_bundle):
    from pdgs.player.bundle import load_bundle
    from pdgs.trainer.export import load_run

    run, bundle_dir = tiny_bundle
    _, avatar, _ = load_run(run)
    b = load_bundle(bundle_dir)
    rng = np.random.default_rng(0)
    deform = rng.normal(0, 0.005, (b.num_vertices, 3)).astype(np.float32)
    pose = b.head_pose[b.train_frames[1] - 1].astype(np.float64)
    # the tiny run's follow weights are near 0: set some as training would, in the run and the bundle alike
    # (one weight per Gaussian: the run's follow field, which would override them, is dropped; the
    # bundle holds per-Gaussian values either way)
    rng_f = np.random.default_rng(5)
    follow = (rng_f.uniform(0, 1, len(b.group)) * (b.group == 0)).astype(np.float32)
    avatar.follow_grid = None
    with torch.no_grad():
        avatar.follow.copy_(torch.as_tensor(follow))
    # and an affine torso motion [A | s], as trainer/torso.py measures one
    torso = (np.eye(3, 4) + rng_f.normal(0, 0.01, (3, 4))).astype(np.float32)
    got_m, got_q, timings = _gpu_posed(b.cloud, b.canonical_means, b.canonical_quats, b.group, b.bind_vertices,
                                       b.bind_weights, b.num_vertices, deform, pose, timing=True,
                                       follow=follow, ref_pose=b.reference_pose, torso=torso)
    with torch.no_grad():
        want = avatar.posed(torch.as_tensor(pose, dtype=torch.float32), torch.as_tensor(deform),
                            torch.as_tensor(torso))
    np.testing.assert_allclose(got_m, want["means"].numpy(), atol=1e-5)
    # Same rotation: quaternions equal up to sign.
    wq = want["quats"].numpy()
    np.testing.assert_allclose(np.abs(np.sum(got_q * wq, 1)), np.sum(wq * wq, 1), rtol=1e-5, atol=1e-6)
    if timings is not None:
        assert list(timings)[:2] == ["deform", "project"] and timings["deform"] >= 0


def test_pose_uniform_holds_the_rotation_quaternion():
    from pdgs.player.gpu.deform import head_pose_record
    from pdgs.player.gpu.layouts import HEAD_POSE_DTYPE

    pose = _random_pose(np.random.default_rng(1))
    ref = _random_pose(np.random.default_rng(2))
    rec = head_pose_record(pose, 7, 3, ref, np.array([0.01, -0.02, 0.03]))  # a translation: [I | s]
    assert rec.nbytes == HEAD_POSE_DTYPE.itemsize == 192
    np.testing.assert_allclose(rec["torso_row0"], [1.0, 0.0, 0.0, 0.01])
    np.testing.assert_allclose(rec["torso_row2"], [0.0, 0.0, 1.0, 0.03])
    affine = np.arange(12.0).reshape(3, 4) / 10
    for i in range(3):
        np.testing.assert_allclose(head_pose_record(pose, 7, 3, ref, affine)[f"torso_row{i}"], affine[i], atol=1e-7)
        np.testing.assert_array_equal(head_pose_record(pose, 7, 3, ref)[f"torso_row{i}"], np.eye(3, 4)[i])
    with pytest.raises(ValueError, match="torso motion"):
        head_pose_record(pose, 7, 3, ref, np.zeros(2))
    rel = pose @ np.linalg.inv(ref)
    np.testing.assert_allclose(rec["rel_row2"], rel[2].astype(np.float32), atol=1e-6)
    np.testing.assert_allclose(np.abs(rec["rel_quat"] @ quat_from_rotmat(rel[:3, :3])), 1.0, atol=1e-6)
    np.testing.assert_allclose(rec["rot_row1"], pose[1].astype(np.float32))
    np.testing.assert_allclose(rec["quat"], quat_from_rotmat(pose[:3, :3]).astype(np.float32))
    assert rec["counts"].tolist() == [7, 3, 0, 0]


def test_a_binding_record_is_the_vertices_group_weights_and_follow():
    from pdgs.player.gpu.deform import binding_records
    from pdgs.player.gpu.layouts import GAUSSIAN_BINDING_DTYPE

    group = np.array([0, 1, 2], np.uint8)
    verts = np.array([[0, 0, 0], [0, 0, 0], [4, 5, 6]], np.int32)
    weights = np.array([[0, 0, 0], [0, 0, 0], [0.2, 0.3, 0.5]], np.float32)
    rec = binding_records(group, verts, weights, np.array([0.25, 0, 0], np.float32))
    assert GAUSSIAN_BINDING_DTYPE.itemsize == 32 and rec.nbytes == 3 * 32
    assert rec["vertices"].tolist() == [[0, 0, 0, 0], [0, 0, 0, 1], [4, 5, 6, 2]]
    np.testing.assert_array_equal(rec["weights"], np.array([[0, 0, 0, 0.25], [0, 0, 0, 0], [0.2, 0.3, 0.5, 0]],
                                                           np.float32))


def test_a_pre_pass_name_cannot_shadow_a_stage():
    from pdgs.player.gpu.renderer import GpuRenderer

    r = GpuRenderer()
    with pytest.raises(ValueError):
        r.add_pre_pass("project", lambda cpass: None)
