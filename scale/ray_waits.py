"""Ray's start-up waits, lengthened for a loaded machine (a 2-core CI runner training beside Ray): the
environment variables, one source for pdgs-batch, the local cluster, the Serve tests and benchmarks.

AGENT_WAIT: the raylet waits 30 s for a node's agents to register, which a loaded machine can take
longer than. SERVE_WAITS: Serve's proxy has 5 s to report ready, and the router asks each replica
for its queue length within 0.1 s, both of which a loaded machine misses."""

from __future__ import annotations

import os

AGENT_WAIT = {"RAY_agent_register_timeout_ms": "120000"}
SERVE_WAITS = {"RAY_SERVE_PROXY_READY_CHECK_TIMEOUT_S": "120", "RAY_SERVE_QUEUE_LENGTH_RESPONSE_DEADLINE_S": "5"}


def set_defaults(waits: dict[str, str]) -> None:
    """Each of `waits` into this process's environment unless it is set already (before Ray starts)."""
    for name, value in waits.items():
        os.environ.setdefault(name, value)
