"""Fixtures of the player's tests: a running `pdgs-serve` on a tiny bundle."""

from __future__ import annotations

import socket
import subprocess
import sys
import threading
from dataclasses import dataclass

import pytest


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@dataclass
class Served:
    port: int
    log: list[str]  # the server's stderr lines so far


@pytest.fixture
def serving(tiny_bundle):
    """`pdgs-serve TINY_BUNDLE --port N --pose still` running; its stderr collected as it comes."""
    port = _free_port()
    proc = subprocess.Popen([sys.executable, "-P", "-m", "pdgs.player.serve", str(tiny_bundle[1]), "--port",
                             str(port), "--pose", "still"], stderr=subprocess.PIPE, text=True)
    served = Served(port, [])
    for line in proc.stderr:
        served.log.append(line)
        if "http://" in line:
            break
    else:
        pytest.fail(f"pdgs-serve did not start (exit {proc.wait()})")
    drain = threading.Thread(target=lambda: served.log.extend(proc.stderr), daemon=True)
    drain.start()
    yield served
    proc.terminate()
    proc.wait(timeout=20)


@pytest.fixture
def server(serving) -> int:
    return serving.port
