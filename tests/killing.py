"""Killing command-line runs for real: start a child process, wait until a condition on disk
holds, then SIGKILL it (no cleanup handler runs, as after `kill -9` or the OOM killer)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

TESTS = Path(__file__).resolve().parent
last_stderr = ""  # the end of the last kill_when child's stderr


def python_cli(module_main: str, args: list[str], setup: str = "") -> list[str]:
    """A command running `module_main` (e.g. "pdgs.trainer.cli:main") on `args` in a fresh
    interpreter, after the Python lines `setup` (the tests' folder is importable)."""
    module, func = module_main.split(":")
    code = (f"import sys; sys.path.insert(0, {str(TESTS)!r})\n{setup}\n"
            f"from {module} import {func}\nsys.exit({func}(sys.argv[1:]))")
    return [sys.executable, "-P", "-c", code, *args]


def run(cmd: list[str], timeout: float = 900) -> subprocess.CompletedProcess:
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)


def kill_when(cmd: list[str], condition: Callable[[], bool], delay: float = 0.0, timeout: float = 900,
              poll: float = 0.002) -> int | None:
    """Start `cmd`, SIGKILL it `delay` s after `condition()` first holds; -> None when it was
    killed, its exit code when it ended first (its stderr's end is then in `last_stderr`)."""
    global last_stderr
    log = tempfile.TemporaryFile()
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=log)
    start = time.monotonic()
    try:
        while proc.poll() is None:
            if condition():
                if delay:
                    time.sleep(delay)
                if proc.poll() is not None:
                    break
                os.kill(proc.pid, signal.SIGKILL)
                proc.wait()
                return None
            if time.monotonic() - start > timeout:
                raise TimeoutError(f"{cmd[:4]}: condition not reached in {timeout} s")
            time.sleep(poll)
        return proc.returncode
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        log.seek(0)
        last_stderr = log.read().decode("utf-8", "replace")[-2000:]
        log.close()


def leftovers(folder: Path) -> list[str]:
    """Hidden temporary names (pdgs.atomic's) anywhere under `folder`."""
    return sorted(str(p.relative_to(folder)) for p in Path(folder).rglob(".*"))


def assert_same_state(a, b, where="checkpoint"):
    """Two checkpoints (nested dicts, lists, tensors, plain values) equal bit for bit; the failing
    key path in the message."""
    import torch

    assert type(a) is type(b), where
    if isinstance(a, torch.Tensor):
        assert a.dtype == b.dtype and a.shape == b.shape and torch.equal(a, b), where
    elif isinstance(a, dict):
        assert a.keys() == b.keys(), where
        for k in a:
            assert_same_state(a[k], b[k], f"{where}[{k!r}]")
    elif isinstance(a, list | tuple):
        assert len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            assert_same_state(x, y, f"{where}[{i}]")
    else:
        assert a == b, where
