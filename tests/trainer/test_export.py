"""pdgs-export: the bundle's files and checksums, the PLY at the reference pose, and the ONNX
motion model equal to the torch one on real features."""

from __future__ import annotations

import hashlib
import json

import numpy as np
import onnxruntime as ort
import pytest
import torch

from pdgs.ply import read_ply
from pdgs.trainer.export import export_bundle, load_run
from pdgs.trainer.export_cli import main
from pdgs.trainer.prepare.dataset import load_dataset
from pdgs.trainer.train import Trainer

from tiny_config import tiny


@pytest.fixture(scope="module")
def run_and_bundle(obama, tmp_path_factory):
    root = tmp_path_factory.mktemp("export")
    trainer = Trainer(obama, root / "run", tiny(canonical=4, joint=4), progress=False)
    trainer.run()
    # Trained heads are near zero after a few steps: make the motion visible to the comparison.
    with torch.no_grad():
        for p in trainer.motion.parameters():
            p.add_(0.05 * torch.randn_like(p))
    trainer.save()
    return root / "run", export_bundle(root / "run", root / "bundle")


def test_bundle_files_and_checksums(run_and_bundle):
    _, bundle = run_and_bundle
    manifest = json.loads((bundle / "bundle.json").read_text())
    assert manifest["format_version"] == 1 and manifest["kind"] == "pdgs-bundle"
    names = {"avatar.ply", "binding.npz", "motion.onnx", "tracks.npz", "background.png"}
    assert set(manifest["files"]) == names
    for name, entry in manifest["files"].items():
        data = (bundle / name).read_bytes()
        assert len(data) == entry["bytes"] and hashlib.sha256(data).hexdigest() == entry["sha256"]
    binding = np.load(bundle / "binding.npz")
    n = manifest["num_gaussians"]
    assert binding["group"].shape == (n,) and binding["bind_vertices"].shape == (n, 3)
    face = binding["group"] == 2
    np.testing.assert_allclose(binding["bind_weights"][face].sum(1), 1.0, atol=1e-5)
    follow = binding["follow"]  # the torso's follow weights: learned for static Gaussians, 0 elsewhere
    assert follow.shape == (n,) and np.all((follow >= 0) & (follow <= 1)) and np.all(follow[binding["group"] != 0] == 0)
    assert set(binding) == {"group", "bind_vertices", "bind_weights", "follow"}
    tracks = np.load(bundle / "tracks.npz")
    assert tracks["head_pose"].shape[1:] == (4, 4) and tracks["blink"].shape == tracks["head_pose"].shape[:1]


def test_the_bundle_plays_the_torso_track_the_run_trained_with(run_and_bundle, tmp_path, monkeypatch):
    """The torso's motion is measured once, by the trainer, and kept in the checkpoint: the export
    writes that track (not one measured again), and a checkpoint of before gets it measured."""
    from pdgs.trainer import export
    from pdgs.trainer.checkpoint import FILENAME, load_checkpoint, save_checkpoint

    run, bundle = run_and_bundle
    state = load_checkpoint(run / FILENAME)
    trained = np.asarray(state["torso"], np.float32)
    assert trained.shape[1:] == (3, 4)  # [A | s] per frame
    np.testing.assert_array_equal(np.load(bundle / "tracks.npz")["torso_motion"], trained)
    marked = tmp_path / "marked"  # a track no measurement gives: the export must copy it
    marked.mkdir()
    state["torso"] = torch.full_like(torch.as_tensor(trained), 0.01)
    save_checkpoint(marked / FILENAME, state)
    monkeypatch.setattr(export, "torso_track", lambda ds, ref: pytest.fail("measured again"))
    out = export_bundle(marked, tmp_path / "b1")
    np.testing.assert_array_equal(np.load(out / "tracks.npz")["torso_motion"], np.full_like(trained, 0.01))
    del state["torso"]  # a checkpoint written before runs kept their track
    save_checkpoint(marked / FILENAME, state)
    monkeypatch.setattr(export, "torso_track", lambda ds, ref: np.full((len(trained), 3, 4), 0.02, np.float32))
    out = export_bundle(marked, tmp_path / "b2")
    np.testing.assert_array_equal(np.load(out / "tracks.npz")["torso_motion"], np.full_like(trained, 0.02))
    state["torso"] = torch.full((len(trained), 3), 0.03)  # a run of before: a translation per frame
    save_checkpoint(marked / FILENAME, state)
    out = export_bundle(marked, tmp_path / "b3")
    want = np.tile(np.eye(3, 4, dtype=np.float32), (len(trained), 1, 1))
    want[:, :, 3] = 0.03
    np.testing.assert_array_equal(np.load(out / "tracks.npz")["torso_motion"], want)


def test_the_bundle_plays_the_head_poses_the_run_refined_and_keeps_the_avatar_reference(run_and_bundle, tmp_path):
    """tracks.npz's head_pose is the checkpoint's (the run's passes refine it, trainer/head_track.py),
    the dataset's for a checkpoint of before; the manifest's reference pose is the avatar's own (the
    seeding frame as tracked, what its static group moves against), whatever its frame's refined pose."""
    from pdgs.trainer.checkpoint import FILENAME, load_checkpoint, save_checkpoint

    run, bundle = run_and_bundle
    state = load_checkpoint(run / FILENAME)
    ds = load_dataset(state["dataset"])
    refined = np.asarray(state["head_pose"], np.float32).copy()
    np.testing.assert_array_equal(np.load(bundle / "tracks.npz")["head_pose"], refined)  # the run's passes
    refined[:, 0, 3] += 0.002  # every frame 2 mm to the right, the seeding frame too
    state["head_pose"] = torch.as_tensor(refined)
    marked = tmp_path / "marked"
    marked.mkdir()
    save_checkpoint(marked / FILENAME, state)
    out = export_bundle(marked, tmp_path / "b1")
    np.testing.assert_array_equal(np.load(out / "tracks.npz")["head_pose"], refined)
    reference = np.asarray(json.loads((out / "bundle.json").read_text())["reference_pose"])
    np.testing.assert_allclose(reference, state["avatar"]["reference_pose"].numpy(), atol=1e-7)
    del state["head_pose"]  # a checkpoint of before: the dataset's poses
    save_checkpoint(marked / FILENAME, state)
    out = export_bundle(marked, tmp_path / "b2")
    np.testing.assert_array_equal(np.load(out / "tracks.npz")["head_pose"], np.asarray(ds.head_pose, np.float32))


def test_manifest_reads_the_model_and_the_folder_is_ordinary(run_and_bundle):
    import os
    import stat

    from pdgs.atomic import current_umask
    from pdgs.bundle_format import read_manifest

    run, bundle = run_and_bundle
    _, _, motion = load_run(run)
    assert read_manifest(bundle)["motion"]["receptive_field"] == motion.receptive_field
    assert stat.S_IMODE(os.stat(bundle).st_mode) == 0o777 & ~current_umask()
    assert all(stat.S_IMODE(os.stat(p).st_mode) == 0o666 & ~current_umask() for p in bundle.iterdir())


def test_ply_is_the_avatar_at_the_reference_pose(run_and_bundle):
    run, bundle = run_and_bundle
    _, avatar, _ = load_run(run)
    manifest = json.loads((bundle / "bundle.json").read_text())
    cloud = read_ply(bundle / "avatar.ply")
    with torch.no_grad():
        posed = avatar.posed(torch.tensor(manifest["reference_pose"], dtype=torch.float32))
    np.testing.assert_allclose(cloud.means, posed["means"].numpy(), atol=1e-6)
    np.testing.assert_allclose(cloud.quats, posed["quats"].numpy(), atol=1e-6)
    np.testing.assert_array_equal(cloud.sh, posed["sh"].numpy())


def test_onnx_equals_torch_on_real_features(run_and_bundle, obama):
    run, bundle = run_and_bundle
    _, _, motion = load_run(run)
    ds = load_dataset(obama)
    t = ds.n_frames
    audio = np.asarray(ds.features, np.float32).reshape(1, t, -1)
    phonemes = np.asarray(ds.phone_tokens, np.int64)[None]
    blink = np.asarray(ds.blink, np.float32)[None]
    session = ort.InferenceSession(str(bundle / "motion.onnx"), providers=["CPUExecutionProvider"])
    for length in (t, 17, 1):
        feeds = {"audio": audio[:, :length], "phonemes": phonemes[:, :length], "blink": blink[:, :length]}
        deform, gate = session.run(["deform", "gate"], feeds)
        with torch.no_grad():
            ref_deform, ref_gate = motion(*(torch.from_numpy(v) for v in feeds.values()))
        assert deform.shape == (1, length, ds.neutral.shape[0], 3)
        assert np.abs(ref_deform.numpy()).max() > 1e-3  # a real motion, not zeros
        assert np.abs(deform - ref_deform.numpy()).max() <= 1e-4
        assert np.abs(gate - ref_gate.numpy()).max() <= 1e-4


def test_export_errors(tmp_path, capsys):
    assert main([str(tmp_path / "nothing"), "--out", str(tmp_path / "b")]) == 2
    assert "no checkpoint" in capsys.readouterr().err
    assert not (tmp_path / "b").exists()
