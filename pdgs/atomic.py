"""Atomic outputs: a file or a whole folder is written under a temporary name beside the target
and renamed into place, so a killed run never leaves a half-written result under the final name.

Everything written here gets the user's ordinary permissions (0666 / 0777 minus the umask, e.g.
0644 files and 0755 folders), not the private 0600 / 0700 that mkstemp / mkdtemp start with."""

from __future__ import annotations

import contextlib
import os
import re
import shutil
import tempfile
from collections.abc import Iterable, Iterator
from pathlib import Path


def current_umask() -> int:
    """The process umask, read without changing it where the OS says it (Linux); else set back at once."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError):
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def make_ordinary(path: str | os.PathLike) -> None:
    """Give a file 0666 & ~umask, a folder 0777 & ~umask: what open() / mkdir() would have made."""
    base = 0o777 if os.path.isdir(path) else 0o666
    os.chmod(path, base & ~current_umask())


def temporary_file_beside(path: str | os.PathLike, suffix: str | None = None) -> Path:
    """A new empty file with ordinary permissions in `path`'s folder, named .NAME.XXXX[suffix]."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=suffix or path.suffix, dir=path.parent)
    os.close(fd)
    make_ordinary(tmp)
    return Path(tmp)


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike, suffix: str | None = None) -> Iterator[Path]:
    """Yield a temporary path in the target's folder; on success it replaces `path`."""
    path = Path(path)
    tmp_path = temporary_file_beside(path, suffix)
    try:
        yield tmp_path
        os.replace(tmp_path, path)
    finally:
        if tmp_path.exists():
            tmp_path.unlink()


@contextlib.contextmanager
def atomic_dir(path: str | os.PathLike) -> Iterator[Path]:
    """Yield an empty temporary folder beside `path`; on success it replaces `path` as a whole (an
    existing folder is moved aside first and removed after), on failure it is removed."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.tmp-", dir=path.parent))
    make_ordinary(tmp)
    try:
        yield tmp
        old = None
        if path.exists():
            old = path.parent / f".{path.name}.old-{os.getpid()}"
            shutil.rmtree(old, ignore_errors=True)
            os.replace(path, old)
        os.replace(tmp, path)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> None:
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)


def atomic_write_text(path: str | os.PathLike, text: str) -> None:
    atomic_write_bytes(path, text.encode("utf-8"))


# The temporary names above: .NAME.XXXXXXXX[.suffix] (mkstemp), .NAME.tmp-XXXXXXXX and .NAME.old-PID.
_LEFTOVER = re.compile(r"^\.(?P<name>.+?)\.(?:tmp-[A-Za-z0-9_]+|old-\d+|[A-Za-z0-9_]{8}(?:\.[A-Za-z0-9]+)?)$")


def remove_leftovers(folder: str | os.PathLike, names: Iterable[str] | None = None) -> list[Path]:
    """Delete the temporary files and folders a killed run left in `folder` (SIGKILL runs no
    cleanup); `names`: only those of these targets. -> the paths removed. Never touches a target."""
    folder = Path(folder)
    wanted = None if names is None else set(names)
    removed = []
    if not folder.is_dir():
        return removed
    for p in folder.iterdir():
        m = _LEFTOVER.match(p.name)
        if m is None or (wanted is not None and m.group("name") not in wanted):
            continue
        if p.is_dir() and not p.is_symlink():
            shutil.rmtree(p, ignore_errors=True)
        else:
            p.unlink(missing_ok=True)
        removed.append(p)
    return removed


class AtomicWriter:
    """A writer whose output exists only once it is closed: used as a context manager it closes on
    success and aborts (removing what it wrote) on an exception. Subclasses define close and abort."""

    def close(self) -> None:
        raise NotImplementedError

    def abort(self) -> None:
        raise NotImplementedError

    def __enter__(self):
        return self

    def __exit__(self, kind, exc, tb):
        if kind is None:
            self.close()
        else:
            self.abort()
