"""Shared test fixtures: where the real media lives, and small deterministic scenes."""

from __future__ import annotations

from pathlib import Path

import pytest

from media import shared_data_dir


@pytest.fixture(scope="session")
def shared_data() -> Path:
    path = shared_data_dir()
    if not path.is_dir():
        pytest.skip(f"real media not found at {path} (set PDGS_SHARED_DATA)")
    return path


@pytest.fixture(scope="session")
def obama(tmp_path_factory, shared_data):
    """The 30 fps Obama clip with its WAV, prepared at 128 px for 3 s (75 frames): shared by the
    preparation, training, export and playing tests."""
    from pdgs.trainer.prepare.cli import main

    out = tmp_path_factory.mktemp("obama") / "ds"
    video = shared_data / "video"
    assert main([str(video / "obama_30s_30fps_silent.mp4"), "--audio", str(video / "obama_30s.wav"),
                 "--out", str(out), "--size", "128", "--max-seconds", "3", "--quiet"]) == 0
    return out


@pytest.fixture(scope="session")
def tiny_bundle(obama, tmp_path_factory):
    """A tiny trained run (4 + 4 steps at 64 px) and its exported bundle, shared by the player's
    tests: -> (run folder, bundle folder). The motion heads are nudged off their zero start so
    that the deformation is visible to comparisons."""
    import torch

    from pdgs.trainer.export import export_bundle
    from pdgs.trainer.train import Trainer

    from tiny_config import tiny

    root = tmp_path_factory.mktemp("tiny_bundle")
    trainer = Trainer(obama, root / "run", tiny(canonical=4, joint=4), progress=False)
    trainer.run()
    gen = torch.Generator().manual_seed(0)
    with torch.no_grad():
        for p in trainer.motion.parameters():
            p.add_(0.05 * torch.randn(p.shape, generator=gen))
    trainer.save()
    return root / "run", export_bundle(root / "run", root / "bundle")
