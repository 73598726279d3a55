"""The stage machinery: each named stage hashes its inputs and settings, writes its outputs
atomically, records a manifest under `stages/`, and is skipped when nothing it depends on changed."""

from __future__ import annotations

import hashlib
import json
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from pdgs.atomic import atomic_write_text, remove_leftovers
from pdgs.checksum import sha256_file
from pdgs.lifetime import die_with_parent


def file_digest(path: Path) -> str:
    """sha256 of a file's content (streamed: no whole-file read)."""
    return sha256_file(path)


def digest(obj) -> str:
    return hashlib.sha256(json.dumps(obj, sort_keys=True, default=str).encode()).hexdigest()[:32]


@dataclass(frozen=True)
class Stage:
    """A named step: `run(ctx) -> info` writes `outputs` (paths relative to the dataset)."""
    name: str
    version: int  # bump when the stage's code changes what it writes
    deps: tuple[str, ...]
    outputs: tuple[str, ...]
    run: Callable
    settings: Callable = field(default=lambda ctx: {})  # what the stage reads besides its deps
    background: bool = False  # run in another process beside the following stages (single-threaded work)


class StageRunner:
    """Runs stages in order against one dataset folder; `force` names stages to redo."""

    def __init__(self, out: Path, stages: list[Stage], force: set[str] = frozenset(), log=None):
        self.out = Path(out)
        self.stages = stages
        self.force = set(force)
        self.keys: dict[str, str] = {}
        self.infos: dict[str, dict] = {}
        self.ran: list[str] = []
        self.skipped: list[str] = []
        self.log = log or (lambda msg: print(msg, file=sys.stderr))
        self._pending: dict[str, tuple] = {}  # background stage -> (future, key, start time)
        self._pool = None

    def manifest_path(self, name: str) -> Path:
        return self.out / "stages" / f"{name}.json"

    def run_all(self, ctx) -> None:
        for folder in (self.out, self.out / "stages"):  # temporary files of a run killed mid-write
            remove_leftovers(folder)
        for st in self.stages:
            key = digest({"stage": st.name, "version": st.version, "settings": st.settings(ctx),
                          "deps": [self.keys[d] for d in st.deps]})
            self.keys[st.name] = key
            mpath = self.manifest_path(st.name)
            present = mpath.is_file() and all((self.out / o).exists() for o in st.outputs)
            if st.name not in self.force and present:
                try:
                    m = json.loads(mpath.read_text())
                except (OSError, json.JSONDecodeError):
                    m = {}
                if m.get("key") == key:
                    self.infos[st.name] = m.get("info", {})
                    self.skipped.append(st.name)
                    self.log(f"[{st.name}] up to date, skipped")
                    continue
            # invalidate first: a crash inside the stage must not leave a manifest that vouches for it
            (self.out / "dataset.json").unlink(missing_ok=True)
            mpath.unlink(missing_ok=True)
            for d in st.deps:
                self._join(d)
            t0 = time.perf_counter()
            if st.background:
                if self._pool is None:
                    import multiprocessing
                    from concurrent.futures import ProcessPoolExecutor
                    # spawn: never fork a process that may hold mediapipe's threads; the worker dies
                    # with this process (a killed run must not go on writing into the dataset)
                    self._pool = ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn"),
                                                     initializer=die_with_parent)
                self._pending[st.name] = (self._pool.submit(st.run, ctx), st, key, t0)
                continue
            self._finish(st, key, st.run(ctx) or {}, time.perf_counter() - t0)
        for name in list(self._pending):
            self._join(name)

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None

    def _join(self, name: str) -> None:
        if name in self._pending:
            fut, st, key, t0 = self._pending.pop(name)
            self._finish(st, key, fut.result() or {}, time.perf_counter() - t0)

    def _finish(self, st: Stage, key: str, info: dict, seconds: float) -> None:
        self.infos[st.name] = info
        self.ran.append(st.name)
        atomic_write_text(self.manifest_path(st.name), json.dumps(
            {"stage": st.name, "key": key, "version": st.version, "seconds": round(seconds, 3),
             "outputs": list(st.outputs), "info": info}, indent=1, default=str) + "\n")
        self.log(f"[{st.name}] done in {seconds:.1f} s")
