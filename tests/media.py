"""Where the tests find things: the repository, and the real media in ../shared/data (or
$PDGS_SHARED_DATA). Importable from every wing's tests (tests/ is on sys.path through conftest)."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def shared_data_dir() -> Path:
    env = os.environ.get("PDGS_SHARED_DATA")
    return Path(env) if env else REPO.parent / "shared" / "data"


SHARED = shared_data_dir()
# Tests that read the larger real media: they run where shared/data is present.
needs_shared = pytest.mark.skipif(not SHARED.is_dir(), reason=f"shared test media not found at {SHARED}")
