"""What is trained is what is played, for a whole avatar: the player's frames (GPU deform, WGSL
render, composite over the bundle's plate) equal the trainer's Trainer.render_frame for the same
deformation and pose (PSNR >= 45 dB)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from pdgs.player.gpu.context import adapter_available

pytestmark = pytest.mark.skipif(not adapter_available(), reason="no wgpu adapter (install mesa-vulkan-drivers)")


def _psnr(a: np.ndarray, b: np.ndarray) -> float:
    mse = float(np.mean((a.astype(np.float64) - b) ** 2))
    return float("inf") if mse == 0 else 10 * np.log10(1.0 / mse)


def test_player_frames_equal_the_trainers_renders(tiny_bundle, obama):
    from pdgs.player.bundle import load_bundle
    from pdgs.player.play import BundlePlayer
    from pdgs.trainer.train import Trainer

    run, bundle_dir = tiny_bundle
    tr = Trainer(obama, run, None, resume=True, progress=False)
    player = BundlePlayer(load_bundle(bundle_dir))
    d = tr.data
    lo, hi = int(d.train_ids[0]), int(d.train_ids[-1]) + 1
    frames = np.array([lo, lo + 17, (lo + hi) // 2, hi - 1])
    with torch.no_grad():
        predicted, _ = tr.predicted_motion(frames, lo, hi)  # the torch motion model's output
        for i, t in enumerate(frames):
            # The model's motion, and the tracked mesh motion (larger, so face binding shows).
            for deform in (predicted[i], d.residuals[t]):
                trained, _ = tr.render_frame(int(t), deform)
                played = player.frame(deform.numpy(), d.poses[t].numpy())
                psnr = _psnr(played, trained.clamp(0, 1).numpy())
                assert psnr >= 45, (int(t), psnr)


def test_a_warmed_player_draws_what_a_cold_one_does_and_keeps_no_timings(tiny_bundle, obama):
    """BundlePlayer.warm (the live paths call it before their clock starts) renders a frame and
    forgets it: the next frame is a cold player's first, pixel for pixel."""
    from pdgs.player.bundle import load_bundle
    from pdgs.player.play import BundlePlayer
    from pdgs.trainer.prepare.dataset import load_dataset

    bundle = load_bundle(tiny_bundle[1])
    ds = load_dataset(obama)
    t = int(ds.train_ids[3])
    deform, pose = np.asarray(ds.residuals[t], np.float32), np.asarray(ds.head_pose[t], np.float64)
    warm = BundlePlayer(bundle)
    warm.warm()
    assert not warm.gpu_ms
    np.testing.assert_array_equal(warm.frame(deform, pose), BundlePlayer(bundle).frame(deform, pose))
