"""A Ray cluster of several nodes on this one machine, for the fault tests and benchmarks: a head and
worker nodes started with `ray start`, a node killed as a lost machine would be (SIGKILL to its
raylet and everything under it), and a stop that ends only the processes this cluster started.

Ray advertises a node's outward address even when told 127.0.0.1 (services.resolve_ip_for_localhost);
inside a network namespace that has only the loopback device it falls back to 127.0.0.1. So callers
run inside `loopback_command(...)`, and no Ray traffic ever leaves the loopback."""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

from pdgs.scale.ray_waits import AGENT_WAIT


def loopback_command(cmd: list[str]) -> list[str]:
    """`cmd` in a new network namespace with only the loopback device, up (needs root or user namespaces)."""
    return ["unshare", "-n", "--", "sh", "-c", 'ip link set lo up && exec "$@"', "sh", *cmd]


def loopback_available() -> str | None:
    """None when loopback_command works here, else why not (one line)."""
    if shutil.which("unshare") is None or shutil.which("ip") is None:
        return "needs unshare and ip (util-linux, iproute2)"
    probe = subprocess.run(loopback_command(["true"]), capture_output=True, text=True)
    if probe.returncode != 0:
        return f"cannot make a loopback-only network namespace ({(probe.stderr.strip() or 'unshare failed')[:200]})"
    return None


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _cmdline(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode("utf-8", "replace")
    except OSError:
        return ""


def _children() -> dict[int, list[int]]:
    kids: dict[int, list[int]] = {}
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                ppid = int(Path(d, "stat").read_text().rsplit(")", 1)[1].split()[1])
            except (OSError, ValueError, IndexError):
                continue
            kids.setdefault(ppid, []).append(int(d.name))
    return kids


def _tree(pids: list[int]) -> list[int]:
    kids, out, todo = _children(), [], list(pids)
    while todo:
        p = todo.pop()
        if p not in out:
            out.append(p)
            todo += kids.get(p, [])
    return out


def _kill(pids: list[int]) -> None:
    for p in pids:
        try:
            os.kill(p, signal.SIGKILL)
        except ProcessLookupError:
            pass


@dataclass
class Node:
    name: str
    manager_port: int
    num_cpus: int

    def raylet(self) -> int | None:
        for d in Path("/proc").iterdir():
            if d.name.isdigit():
                line = _cmdline(int(d.name))
                if "raylet/raylet" in line and f"--node_manager_port={self.manager_port} " in line + " ":
                    return int(d.name)
        return None


class LocalCluster:
    """with LocalCluster() as c: c.add_worker(1); ... c.address  (call inside loopback_command)."""

    def __init__(self, head_cpus: int = 0, start_timeout_s: float = 120.0):
        self.temp = Path(tempfile.mkdtemp(prefix="pdgsray-", dir="/tmp"))  # short: socket paths are limited
        self.port = free_port()
        self.address = f"127.0.0.1:{self.port}"
        self.head_cpus = head_cpus
        self.timeout = start_timeout_s
        self.nodes: list[Node] = []
        self._ray = str(Path(sys.executable).with_name("ray"))
        # lost nodes are noticed in about a second instead of Ray's 30 s default
        self.env = dict(os.environ, RAY_health_check_period_ms="500", RAY_health_check_timeout_ms="1000",
                        RAY_health_check_failure_threshold="3", RAY_USAGE_STATS_ENABLED="0", **AGENT_WAIT)

    def _start(self, args: list[str]) -> None:
        subprocess.run([self._ray, "start", *args, "--disable-usage-stats"], check=True, env=self.env,
                       stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, timeout=self.timeout)

    def __enter__(self) -> LocalCluster:
        try:
            self._start(["--head", f"--port={self.port}", f"--num-cpus={self.head_cpus}", "--num-gpus=0",
                         "--include-dashboard=false", f"--temp-dir={self.temp}"])
        except BaseException:
            self.stop()
            raise
        return self

    def __exit__(self, *exc) -> None:
        self.stop()

    def add_worker(self, num_cpus: int = 1, wait: bool = True) -> Node:
        node = Node(f"worker{len(self.nodes) + 1}", free_port(), num_cpus)
        self._start([f"--address={self.address}", f"--num-cpus={num_cpus}", "--num-gpus=0",
                     f"--node-manager-port={node.manager_port}"])
        self.nodes.append(node)
        if wait:
            self.wait_for_cpus()
        return node

    def alive_cpus(self) -> float:
        """The CPUs of the live nodes, as `ray status` would count them (from a short-lived driver)."""
        code = ("import ray, sys; ray.init(address=sys.argv[1], logging_level='ERROR', log_to_driver=False); "
                "print(sum(n['Resources'].get('CPU', 0) for n in ray.nodes() if n['Alive']))")
        res = subprocess.run([sys.executable, "-P", "-c", code, self.address], capture_output=True, text=True,
                             env=self.env, timeout=self.timeout)
        return float(res.stdout.strip().splitlines()[-1]) if res.returncode == 0 and res.stdout.strip() else -1.0

    def wait_for_cpus(self) -> None:
        want = self.head_cpus + sum(n.num_cpus for n in self.nodes)
        end = time.monotonic() + self.timeout
        while self.alive_cpus() < want:
            if time.monotonic() > end:
                raise TimeoutError(f"the cluster did not reach {want} CPUs in {self.timeout:.0f} s")
            time.sleep(0.5)

    def kill_node(self, node: Node) -> int:
        """SIGKILL the node's raylet and every process under it (its workers and what they run), as
        when its machine is lost; -> how many processes were killed."""
        raylet = node.raylet()
        if raylet is None:
            return 0
        pids = _tree([raylet])
        _kill(pids)
        self.nodes.remove(node)
        return len(pids)

    def stop(self) -> None:
        """SIGKILL every process of this cluster: those whose command line names its temporary folder,
        its address or its nodes' ports, and everything under them; then remove the folder."""
        marks = [str(self.temp), self.address + " ", self.address + ","]
        marks += [f"--node_manager_port={n.manager_port} " for n in self.nodes]
        roots = []
        for d in Path("/proc").iterdir():
            if d.name.isdigit() and int(d.name) != os.getpid():
                line = _cmdline(int(d.name)) + " "
                if any(m in line for m in marks):
                    roots.append(int(d.name))
        _kill(_tree(roots))
        shutil.rmtree(self.temp, ignore_errors=True)
