"""What made a dataset, a run or a bundle: the command, the project version and commit, when.

The commit comes from the source tree when the package runs from one (a git checkout, an editable
install), else from `pdgs/build_commit.txt`, which `setup.sh` writes before a regular install
(`unknown` when neither is there). A tree with uncommitted changes to tracked files records
`<hash>-dirty`: such a run cannot be rebuilt from the repository alone."""

from __future__ import annotations

import shlex
import subprocess
import sys
import time
from pathlib import Path

import pdgs

BUILD_COMMIT_FILE = Path(pdgs.__file__).resolve().parent / "build_commit.txt"


def _git(root: Path, *args: str) -> str | None:
    try:
        out = subprocess.run(["git", "-C", str(root), *args], capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.TimeoutExpired):
        return None
    return out.stdout.strip() if out.returncode == 0 else None


def source_commit(root: Path) -> str | None:
    """HEAD of the git work tree at `root` (with `-dirty` for changed tracked files), or None."""
    head = _git(root, "rev-parse", "HEAD")
    if not head:
        return None
    changed = _git(root, "status", "--porcelain", "--untracked-files=no")
    return head + ("-dirty" if changed else "")


def project_commit() -> str:
    """The commit of the running code (see the module's doc)."""
    root = Path(pdgs.__file__).resolve().parent.parent
    if (root / "pyproject.toml").is_file() and (root / ".git").exists():
        found = source_commit(root)
        if found:
            return found
    if BUILD_COMMIT_FILE.is_file():
        return BUILD_COMMIT_FILE.read_text().strip() or "unknown"
    return "unknown"


def command_line(prog: str, argv: list[str] | None) -> str:
    """The command as a user would type it: `prog` and its arguments, shell-quoted."""
    args = sys.argv[1:] if argv is None else list(argv)
    return shlex.join([prog, *args])


def record(prog: str, argv: list[str] | None) -> dict:
    """{"command", "version", "commit", "at"}: the provenance of what `prog` is writing now."""
    return {"command": command_line(prog, argv), "version": pdgs.__version__, "commit": project_commit(),
            "at": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}
