"""pdgs-batch's view of its items: states, the progress lines on stderr, the closing table and the
summary file (OUT/batch-summary.json, docs/scale.md)."""

from __future__ import annotations

import json
import sys
import time
from dataclasses import asdict, dataclass

from pdgs.atomic import atomic_write_text

STATES = ("waiting", "queued", "running", "done", "skipped", "failed", "blocked")
# waiting: for its dependencies; queued: a Ray task waiting for a worker with its resources;
# skipped: finished by an earlier run of the same manifest (nothing changed); blocked: a dependency
# failed, so it was never started
SUMMARY_VERSION = 1


@dataclass
class Status:
    id: str
    kind: str
    output: str
    state: str = "waiting"
    attempt: int = 0
    resumed: bool = False
    seconds: float | None = None
    host: str | None = None
    error: str | None = None
    log: str | None = None
    started: float | None = None  # monotonic, while running
    submitted: float = 0.0  # wall clock (compared with the runner's started record)


class Progress:
    """Holds every item's Status; prints a line on stderr at each change (and, while work runs, at
    least every `every_s`), unless quiet."""

    def __init__(self, statuses: list[Status], quiet: bool = False, every_s: float = 30.0):
        self.items = {s.id: s for s in statuses}
        self.quiet = quiet
        self.every_s = every_s
        self._last = 0.0
        self.start = time.monotonic()

    def counts(self) -> dict[str, int]:
        return {k: sum(s.state == k for s in self.items.values()) for k in STATES}

    def line(self) -> str:
        """[2/6 done, 1 running, 1 queued, 2 waiting, 0 failed]"""
        c = self.counts()
        text = f"{c['done'] + c['skipped']}/{len(self.items)} done"
        for k in ("running", "queued", "waiting", "failed", "blocked"):
            if c[k] or k in ("running", "failed"):
                text += f", {c[k]} {k}"
        return f"[{text}]"

    def say(self, message: str) -> None:
        """One progress line on stderr: the counts, then what changed."""
        if not self.quiet:
            print(f"pdgs-batch: {self.line()} {message}", file=sys.stderr, flush=True)
        self._last = time.monotonic()

    def tick(self) -> None:
        """A progress line naming the running items when none was printed for every_s."""
        if self.counts()["running"] and time.monotonic() - self._last >= self.every_s:
            now = time.monotonic()
            self.say("running: " + ", ".join(f"{s.id} ({s.kind}, {now - s.started:.0f} s)"
                                             for s in self.items.values() if s.state == "running"))

    def table(self) -> str:
        """id, kind, state, attempts, seconds, and the output (or why there is none)."""
        rows = [("item", "kind", "state", "tries", "seconds", "output / reason")]
        for s in self.items.values():
            where = s.output if s.state in ("done", "skipped") else (s.error or "")
            tries = str(s.attempt) + (" (resumed)" if s.resumed else "") if s.attempt else "-"
            rows.append((s.id, s.kind, s.state, tries, "-" if s.seconds is None else f"{s.seconds:.1f}", where))
        widths = [max(len(r[i]) for r in rows) for i in range(5)]
        return "\n".join("  ".join(c.ljust(w) for c, w in zip(r[:5], widths, strict=True)) + "  " + r[5]
                         for r in rows)

    def write_summary(self, path, manifest: str, address: str, resources: dict) -> dict:
        doc = {"format": "pdgs-batch-summary", "version": SUMMARY_VERSION, "manifest": manifest,
               "ray_address": address, "cluster_resources": resources,
               "wall_seconds": round(time.monotonic() - self.start, 2), "counts": self.counts(),
               "items": [{k: v for k, v in asdict(s).items() if k not in ("started", "submitted")}
                         for s in self.items.values()]}
        atomic_write_text(path, json.dumps(doc, indent=1) + "\n")
        return doc
