"""How many client-rendered live sessions pdgs-serve holds: each costs CPU (phones, features, the ONNX
motion model) and no GPU, so a new one is admitted while the sessions in progress keep up with real
time and the process's CPU use leaves room for one more; and how a client's audio is paced (a client
cannot send faster than real time, or more than a session may last)."""

from __future__ import annotations

import os
import time
from collections import deque

from pdgs.timebase import SAMPLE_RATE

AHEAD_S = 2.0  # a client's audio may run this far ahead of real time (jitter, a burst); then it waits
MAX_SESSION_S = 3600.0  # audio one session may send in all; more is cut off
HEADROOM = 0.85  # share of the cores the sessions may use together
WINDOW_S = 10.0  # CPU use is measured over this many seconds
BEHIND_SLACK_S = 0.25  # a session whose frames come later than its lookahead + phone delay + this is behind


class Throttle:
    """A client's audio against the wall clock: wait_s(n, now) -> seconds to hold its next n samples
    back so that it stays within AHEAD_S of real time; refusal(n) -> why it is cut off, or None."""

    def __init__(self, ahead_s: float = AHEAD_S, max_seconds: float = MAX_SESSION_S):
        self.ahead_s, self.max_seconds = ahead_s, max_seconds
        self.start: float | None = None
        self.received = 0  # samples

    def refusal(self, n: int) -> str | None:
        if (self.received + n) / SAMPLE_RATE > self.max_seconds:
            return (f"this session has had {self.received / SAMPLE_RATE:.1f} s of audio, at most "
                    f"{self.max_seconds:g} s is taken: cut off")
        return None

    def wait_s(self, n: int, now: float) -> float:
        if self.start is None:
            self.start = now
        self.received += n
        ahead = self.received / SAMPLE_RATE - (now - self.start)
        return max(0.0, ahead - self.ahead_s)


class Capacity:
    """The client-rendered sessions in progress and whether one more fits."""

    def __init__(self, max_sessions: int | None = None, cores: int | None = None, headroom: float = HEADROOM):
        self.max_sessions = max_sessions
        self.cores = cores or os.cpu_count() or 1
        self.headroom = headroom
        self.sessions: list = []
        self._cpu: deque = deque()  # (wall, process CPU seconds)
        self.refused = 0

    @property
    def active(self) -> int:
        return len(self.sessions)

    def add(self, session) -> None:
        self.sessions.append(session)

    def remove(self, session) -> None:
        if session in self.sessions:
            self.sessions.remove(session)

    def cpu_rate(self) -> float:
        """The process's CPU seconds per wall second over the last WINDOW_S (all its threads)."""
        now, cpu = time.perf_counter(), time.process_time()
        self._cpu.append((now, cpu))
        while len(self._cpu) > 2 and now - self._cpu[1][0] > WINDOW_S:
            self._cpu.popleft()
        (t0, c0) = self._cpu[0]
        return (cpu - c0) / (now - t0) if now - t0 > 0.5 else 0.0

    def _why_not(self) -> str | None:
        n = self.active
        if self.max_sessions is not None and n >= self.max_sessions:
            return f"{n} live sessions, the most this server takes (--max-sessions {self.max_sessions})"
        behind = [s for s in self.sessions if s.falling_behind()]
        if behind:
            return f"{len(behind)} of the {n} live sessions are falling behind real time"
        rate = self.cpu_rate()
        if n and rate * (n + 1) / n > self.cores * self.headroom:
            return (f"{n} live sessions use {rate:.2f} of {self.cores} cores; one more would not keep up "
                    f"with real time")
        return None

    def admits(self) -> bool:
        return self._why_not() is None

    def refusal(self) -> str:
        self.refused += 1
        return f"busy: {self._why_not() or 'no room'}"
