"""One batch item run on a Ray worker: its pdgs command in a child process that dies with the worker,
under a lock on the shared folder, resumed where a lost attempt stopped, recorded when done."""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

from pdgs.atomic import atomic_write_text, remove_leftovers
from pdgs.scale.work import entry_point, read_record, state_path

LOCK_WAIT_S = 1.0  # between tries at a lock still held by a lost attempt's child on another node


def _die_with_parent() -> None:
    """In the child, before exec: SIGKILL it when the worker that started it dies (Linux), so a lost
    worker leaves no training that goes on writing beside its retry."""
    try:
        import ctypes

        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


@contextlib.contextmanager
def _locked(path: Path):
    """An exclusive lock on `path`, held by this process and the child it hands the fd to: a retry
    waits while an earlier attempt's child (on a node whose death the lock cannot see) still runs."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        while True:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                break
            except BlockingIOError:
                time.sleep(LOCK_WAIT_S)
        yield fd
    finally:
        os.close(fd)


def _error_line(log: Path, command: str, code: int) -> str:
    """The command's own one-line error (its last `pdgs-...: error:` line), else its last line."""
    try:
        lines = [ln.strip() for ln in log.read_text(errors="replace").replace("\r", "\n").splitlines() if ln.strip()]
    except OSError:
        lines = []
    for ln in reversed(lines[-200:]):
        if ln.startswith(f"{command}: "):
            return ln
    tail = lines[-1] if lines else "no output"
    return f"{command} exited with status {code}: {tail[:300]}"


def _clear(output: Path) -> None:
    if output.is_dir() and not output.is_symlink():
        shutil.rmtree(output)
    elif output.exists() or output.is_symlink():
        output.unlink()


def run_item(spec: dict) -> dict:
    """Run one item (spec from pdgs.scale.batch: id, kind, command, args, out, output, fingerprint,
    threads) -> {"state": "done" | "failed", "attempt", "resumed", "seconds", "error", "log", ...}."""
    out, output = Path(spec["out"]), Path(spec["output"])
    started_path = state_path(out, spec["id"], "started.json")
    log = state_path(out, spec["id"], "log")
    with _locked(state_path(out, spec["id"], "lock")) as lock_fd:
        before = read_record(started_path) or {}
        same = before.get("fingerprint") == spec["fingerprint"]
        if not same:
            _clear(output)  # made by a different version of this item: it would be resumed wrongly
        attempt = before.get("attempt", 0) + 1 if same else 1
        args = list(spec["args"])
        resumed = spec["kind"] == "train" and (output / "checkpoint.pt").is_file()
        if resumed:
            args.append("--resume")
        remove_leftovers(output.parent, [output.name])  # what a killed attempt left under temporary names
        atomic_write_text(started_path, _json({"fingerprint": spec["fingerprint"], "attempt": attempt,
                                               "host": socket.gethostname(), "pid": os.getpid(),
                                               "started": time.time(), "resumed": resumed}))
        module, func = entry_point(spec["command"]).split(":")
        code = f"import sys\nfrom {module} import {func}\nsys.exit({func}(sys.argv[1:]))"
        threads = str(max(1, int(spec.get("threads", 1))))
        env = dict(os.environ, OMP_NUM_THREADS=threads, MKL_NUM_THREADS=threads)
        start = time.monotonic()
        with open(log, "a", encoding="utf-8") as f:
            f.write(f"--- attempt {attempt} on {socket.gethostname()}: {spec['command']} {' '.join(args)}\n")
            f.flush()
            proc = subprocess.run([sys.executable, "-P", "-c", code, *args], stdin=subprocess.DEVNULL, stdout=f,
                                  stderr=subprocess.STDOUT, env=env, pass_fds=(lock_fd,),
                                  preexec_fn=_die_with_parent)
        seconds = time.monotonic() - start
        result = {"state": "done" if proc.returncode == 0 else "failed", "attempt": attempt, "resumed": resumed,
                  "seconds": round(seconds, 2), "log": str(log), "host": socket.gethostname()}
        if proc.returncode != 0:
            result["error"] = _error_line(log, spec["command"], proc.returncode)
            return result
        if not output.exists():
            result.update(state="failed", error=f"{spec['command']} exited 0 but wrote no {output}")
            return result
        atomic_write_text(state_path(out, spec["id"], "done.json"),
                          _json({"fingerprint": spec["fingerprint"], "output": str(output), "finished": time.time(),
                                 **result}))
        return result


def _json(doc: dict) -> str:
    return json.dumps(doc, indent=1) + "\n"
