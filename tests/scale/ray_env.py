"""What the Ray tests need: Ray itself (the [scale] extra) and a loopback-only network namespace, so
that no Ray traffic leaves 127.0.0.1 (pdgs.scale.local_cluster); the tests skip with the reason."""

from __future__ import annotations

import importlib.util
import os
import subprocess
import sys

import pytest


def need_ray_on_loopback() -> None:
    if importlib.util.find_spec("ray") is None:
        pytest.skip("Ray is not installed (pip install '.[scale]'; setup.sh installs it)")
    from pdgs.scale.local_cluster import loopback_available

    why = loopback_available()
    if why:
        pytest.skip(f"Ray tests run in a loopback-only network namespace: {why}")


def run_on_loopback(args: list[str], timeout: float) -> subprocess.CompletedProcess:
    """A Python command line (`-P` arguments) in a fresh interpreter inside a loopback-only namespace."""
    from pdgs.scale.local_cluster import loopback_command

    env = dict(os.environ, RAY_USAGE_STATS_ENABLED="0")
    return subprocess.run(loopback_command([sys.executable, "-P", *args]), capture_output=True, text=True,
                          timeout=timeout, env=env)


def batch(args: list[str], timeout: float = 600) -> subprocess.CompletedProcess:
    return run_on_loopback(["-c", "import sys\nfrom pdgs.scale.batch import main\nsys.exit(main(sys.argv[1:]))",
                            *args], timeout)
