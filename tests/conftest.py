"""Shared test fixtures: a prepared dataset and a tiny trained bundle, both built from the committed
fixtures (tests/fixtures), so that a clean clone runs them; and where the real media lives."""

from __future__ import annotations

from pathlib import Path

import pytest

from media import FACE_VIDEO_30FPS, FACE_WAV, SHARED, SPEECH, shared_data_dir


def pytest_configure(config):
    config.addinivalue_line("markers", "needs_shared: reads the real media in ../shared/data (deselected without it)")


def _needs_shared(item) -> bool:
    return item.get_closest_marker("needs_shared") is not None or "shared_data" in getattr(item, "fixturenames", ())


def pytest_collection_modifyitems(config, items):
    if SHARED.is_dir():
        return
    gone = [it for it in items if _needs_shared(it)]
    if gone:
        items[:] = [it for it in items if not _needs_shared(it)]
        config.hook.pytest_deselected(items=gone)
        config._pdgs_deselected = len(gone)  # read back by the summary below


def pytest_report_header(config):
    state = "present" if SHARED.is_dir() else "absent: the tests that need it are deselected"
    return f"shared media: {SHARED} ({state})"


def pytest_terminal_summary(terminalreporter, exitstatus, config):
    n = getattr(config, "_pdgs_deselected", 0)
    if n:
        terminalreporter.write_line(f"{n} tests need the real media in {SHARED} (absent): deselected, not run")


@pytest.fixture(scope="session")
def shared_data() -> Path:
    """../shared/data, for the tests that need the larger real media (they skip without it)."""
    path = shared_data_dir()
    if not path.is_dir():
        pytest.skip(f"real media not found at {path} (set PDGS_SHARED_DATA)")
    return path


@pytest.fixture(scope="session")
def obama(tmp_path_factory):
    """The committed 30 fps face clip (the shipped Obama avatar, rendered) with its speech as a
    separate WAV and the transcript of its first sentence, prepared at 128 px for 3 s (75 frames):
    shared by the preparation, training, export, evaluation and playing tests."""
    from pdgs.trainer.prepare.cli import main

    out = tmp_path_factory.mktemp("obama") / "ds"
    assert main([str(FACE_VIDEO_30FPS), "--audio", str(FACE_WAV), "--transcript", str(SPEECH / "peter.txt"),
                 "--out", str(out), "--size", "128", "--max-seconds", "3", "--quiet"]) == 0
    return out


@pytest.fixture(scope="session")
def tiny_bundle(obama, tmp_path_factory):
    """A tiny trained run (4 + 4 steps at 64 px) and its exported bundle, shared by the player's
    tests: -> (run folder, bundle folder). The motion heads are nudged off their zero start so
    that the deformation is visible to comparisons."""
    from tiny_config import nudged_bundle, tiny

    return nudged_bundle(obama, tmp_path_factory.mktemp("tiny_bundle"), tiny(canonical=4, joint=4))
