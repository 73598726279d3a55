"""Errors a command reports as one clear line (and a non-zero exit) instead of a traceback, and
the one wrapper every command line (pdgs-prepare, -train, -export, -play, -eval) runs through."""

from __future__ import annotations

import subprocess
import sys

EXIT_ERROR = 2          # bad input, a missing file or driver, a full disk: one line on stderr
EXIT_INTERRUPTED = 130  # Ctrl-C (128 + SIGINT)


class PdgsError(Exception):
    """A user-facing failure: bad input, a missing driver, an unreadable file."""


class FormatError(PdgsError, ValueError):
    """A file that does not follow its documented format."""


# The optional parts of an install, by the module a command misses: how to get each.
EXTRAS = {
    "torch": "the trainer's extra: pip install '.[train]' (docs/install.md)",
    "onnx": "the trainer's extra: pip install '.[train]' (docs/install.md)",
    "safetensors": "the trainer's extra: pip install '.[train]' (docs/install.md)",
    "mediapipe": "mediapipe, installed apart: pip install --no-deps mediapipe==0.10.21 (docs/install.md)",
    "ray": "the scale extra: pip install '.[scale]' (docs/scale.md)",
}


def missing_extra(exc: BaseException) -> str | None:
    """The one line for an import of an optional package that is not installed, else None."""
    if not isinstance(exc, ModuleNotFoundError) or not exc.name:
        return None
    top = exc.name.split(".")[0]
    return f"{top} is not installed: this command needs {EXTRAS[top]}" if top in EXTRAS else None


def error_line(exc: BaseException) -> str:
    """The one line that describes a failure a user can act on (no traceback)."""
    if isinstance(exc, OSError) and (exc.filename or exc.strerror):
        where = f"{exc.filename}: " if exc.filename else ""
        return f"{where}{exc.strerror or exc}"
    if isinstance(exc, MemoryError):
        return "out of memory" + (f" ({exc})" if str(exc) else "")
    if isinstance(exc, subprocess.CalledProcessError):
        cmd = exc.cmd[0] if isinstance(exc.cmd, list | tuple) and exc.cmd else exc.cmd
        return f"{cmd} failed with exit status {exc.returncode}"
    return str(exc) or type(exc).__name__


def exit_code_of(prog: str, fn, *args, interrupted: str = "interrupted", **kwargs) -> int:
    """Run fn(*args, **kwargs) as a command's body and return the process exit status.

    fn's own int result is the status (None counts as 0). A PdgsError, OSError, MemoryError or a
    failed subprocess becomes one `prog: error: ...` line on stderr and status 2, and so does a missing
    optional package (EXTRAS: torch without the trainer's extra, mediapipe, ray); Ctrl-C one
    `prog: <interrupted>` line and 130. Anything else is a bug and keeps its traceback."""
    try:
        code = fn(*args, **kwargs)
    except (PdgsError, OSError, MemoryError, subprocess.CalledProcessError) as exc:
        print(f"{prog}: error: {error_line(exc)}", file=sys.stderr)
        return EXIT_ERROR
    except ModuleNotFoundError as exc:  # an optional extra not installed: one line; another is a bug
        line = missing_extra(exc)
        if line is None:
            raise
        print(f"{prog}: error: {line}", file=sys.stderr)
        return EXIT_ERROR
    except KeyboardInterrupt:
        print(f"{prog}: {interrupted}", file=sys.stderr)
        return EXIT_INTERRUPTED
    return int(code) if isinstance(code, int) else 0
