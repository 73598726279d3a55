"""Where the tests find things: the repository, its committed fixtures (tests/fixtures, built by
scripts/make_fixtures.py, described in tests/fixtures/README.md), and the larger real media in
../shared/data (or $PDGS_SHARED_DATA). Importable from every wing's tests (tests/ is on sys.path
through conftest)."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
FIXTURES = REPO / "tests" / "fixtures"
# A rendered talking head: 4.4 s, 256x256, 25 fps, the speech inside as AAC (HDTF-like) ...
FACE_VIDEO = FIXTURES / "face_25fps.mp4"
# ... and the same frames at 30 fps without audio, the speech beside it (16 kHz mono WAV).
FACE_VIDEO_30FPS = FIXTURES / "face_30fps_silent.mp4"
FACE_WAV = FIXTURES / "face.wav"
# Two sentences of synthetic speech (22.05 kHz mono FLAC), each with its exact transcript (.txt);
# "peter" is also what the first 3 s of the face videos say.
SPEECH = FIXTURES / "speech"


def shared_data_dir() -> Path:
    env = os.environ.get("PDGS_SHARED_DATA")
    return Path(env) if env else REPO.parent / "shared" / "data"


SHARED = shared_data_dir()
# Tests (or parameters) that read the larger real media: they run where shared/data is present. Without
# it conftest deselects them (the run's header and summary say how many), so that a clean clone's
# "skipped" counts only what is missing from the machine (a CUDA device, an optional package).
needs_shared = pytest.mark.needs_shared
