"""Child processes that end with their parent: a helper process (ffmpeg fed frames, a worker of a
process pool) must not outlive a PD-GS command killed with SIGKILL, where no cleanup code runs.
Otherwise ffmpeg, seeing its input end, would finish a valid-looking video of a killed run, and a
pool worker would go on writing into a dataset that is being prepared again."""

from __future__ import annotations

import ctypes
import ctypes.util
import functools
import signal
import sys
import threading

PR_SET_PDEATHSIG = 1  # linux/prctl.h


@functools.cache
def _prctl():
    """libc's prctl, resolved in the parent (no dlopen between fork and exec), or None."""
    if not sys.platform.startswith("linux"):
        return None
    try:
        return ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True).prctl
    except (OSError, AttributeError):
        return None


def die_with_parent() -> bool:
    """In a child process (a pool's initializer): ask Linux to SIGKILL this process when its
    parent ends. -> whether it was set (False where the OS has no such request)."""
    prctl = _prctl()
    return prctl is not None and prctl(PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0) == 0


def child_preexec():
    """A preexec_fn for subprocess.Popen that makes the child die with this process, or None off
    Linux and off the main thread (Linux signals when the creating *thread* ends)."""
    if _prctl() is None or threading.current_thread() is not threading.main_thread():
        return None
    return die_with_parent
