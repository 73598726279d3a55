"""Ray's cost and gain on this machine: jobs per hour of the same pdgs-play items run one after another
without Ray, and by pdgs-batch on a local Ray cluster with 1 and 2 one-CPU worker nodes; and how many
live sessions 1 and 2 Ray Serve replicas hold in real time.

    .venv/bin/python -P benchmarks/scale.py [--bundle exported_models/obama] [--jobs 4] [--skip-serve]

Runs itself in a loopback-only network namespace (pdgs.scale.local_cluster). A job renders one
sentence of tests/fixtures/speech to an mp4. The Ray rows count pdgs-batch's wall time (driver
connect, scheduling, the tasks) but not the cluster's start, shown beside it; every run's jobs have
one thread each (OMP_NUM_THREADS=1, as a one-CPU task), after one untimed job that warms the caches.
The serve rows: for R replicas of one server-rendered session each, R + 1 clients (started 1 s apart) send the sentence
in real time; a session is held in real time when it gets every frame and its closing stats without
repeated pictures (the renderer kept up). Prints markdown tables; the ratio column is against the
sequential run of the same invocation."""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SPEECH = ROOT / "tests" / "fixtures" / "speech"
INSIDE = "PDGS_SCALE_BENCH_INSIDE"


def manifest(path: Path, bundle: Path, jobs: int) -> Path:
    lines = ["version = 1"]
    for j in range(jobs):
        name = ("peter", "mother")[j % 2]
        lines += ["[[play]]", f'id = "job{j}"', f'bundle = "{bundle}"', f'audio = "{SPEECH / name}.flac"',
                  f'transcript = "{SPEECH / name}.txt"', 'args = ["--quiet"]']
    path.write_text("\n".join(lines) + "\n")
    return path


def sequential(bundle: Path, jobs: int, out: Path, warm: bool = False) -> float:
    """The jobs one after another, each on one thread as a one-CPU Ray task has (OMP_NUM_THREADS=1)."""
    code = "import sys\nfrom pdgs.player.cli import main\nsys.exit(main(sys.argv[1:]))"
    env = dict(os.environ, OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")
    start = time.monotonic()
    for j in range(1 if warm else jobs):
        name = ("peter", "mother")[j % 2]
        subprocess.run([sys.executable, "-P", "-c", code, str(bundle), "--audio", str(SPEECH / f"{name}.flac"),
                        "--transcript", str(SPEECH / f"{name}.txt"), "--out", str(out / f"job{j}.mp4"), "--quiet"],
                       check=True, capture_output=True, env=env)
    return time.monotonic() - start


def on_ray(bundle: Path, jobs: int, workers: int, tmp: Path) -> tuple[float, float]:
    """-> (cluster start seconds, pdgs-batch wall seconds)."""
    from pdgs.scale.local_cluster import LocalCluster

    t0 = time.monotonic()
    with LocalCluster() as cluster:
        for _ in range(workers):
            cluster.add_worker(1, wait=False)
        cluster.wait_for_cpus()
        started = time.monotonic() - t0
        m = manifest(tmp / f"m{workers}.toml", bundle, jobs)
        code = "import sys\nfrom pdgs.scale.batch import main\nsys.exit(main(sys.argv[1:]))"
        t1 = time.monotonic()
        subprocess.run([sys.executable, "-P", "-c", code, str(m), "--out", str(tmp / f"ray{workers}"), "--address",
                        cluster.address, "--quiet"], check=True, capture_output=True, env=cluster.env)
        return started, time.monotonic() - t1


def serve_row(bundle: Path, replicas: int) -> dict:
    """R replicas, R + 1 clients at once -> served, held in real time, refused."""
    import logging

    import ray
    import ray.serve._private.api as serve_api
    from ray import serve

    sys.path.insert(0, str(ROOT / "tests" / "scale"))
    from serve_scenario import client, speech  # noqa: E402 (the test's client, reused)

    from pdgs.scale.local_cluster import free_port
    from pdgs.scale.serve_app import build

    serve_api.HTTP_PROXY_TIMEOUT = 600
    ray.init(num_cpus=2, include_dashboard=False, logging_level=logging.WARNING, log_to_driver=False)
    try:
        port = free_port()
        serve.start(http_options={"host": "127.0.0.1", "port": port})
        serve.run(build({"bundle": str(bundle), "replicas": replicas, "sessions_per_replica": 1, "num_cpus": 0.5}),
                  name="pdgs-serve", route_prefix="/")
        pcm = speech(str(SPEECH / "peter.flac"))

        async def one():
            try:
                return await client(f"ws://127.0.0.1:{port}/ws?render=server", pcm)
            except Exception as exc:  # noqa: BLE001 (a refused handshake: HTTP 503 from Serve)
                return {"refused": str(exc)[:80]}

        async def all_at_once():  # started 1 s apart: Serve's router then knows which replicas are full
            tasks = []
            for _ in range(replicas + 1):
                tasks.append(asyncio.create_task(one()))
                await asyncio.sleep(1.0)
            return await asyncio.gather(*tasks)

        seen = asyncio.run(all_at_once())
    finally:
        serve.shutdown()
        ray.shutdown()
    served = [s for s in seen if "stats" in s]
    real_time = [s for s in served if not s["stats"].get("repeated_pictures")]
    return {"replicas": replicas, "clients": replicas + 1, "served": len(served), "real_time": len(real_time),
            "refused": sum("refused" in s or "busy" in s for s in seen),
            "repeated": [s["stats"].get("repeated_pictures", 0) for s in served]}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--bundle", type=Path, default=ROOT / "exported_models" / "obama")
    ap.add_argument("--jobs", type=int, default=4)
    ap.add_argument("--skip-serve", action="store_true")
    args = ap.parse_args(argv)
    if os.environ.get(INSIDE) != "1":
        from pdgs.scale.local_cluster import loopback_available, loopback_command
        from pdgs.scale.ray_waits import AGENT_WAIT, SERVE_WAITS

        why = loopback_available()
        if why:
            print(f"scale.py: {why}", file=sys.stderr)
            return 2
        env = dict(os.environ, **{INSIDE: "1", "RAY_USAGE_STATS_ENABLED": "0"}, **AGENT_WAIT, **SERVE_WAITS)
        return subprocess.run(loopback_command([sys.executable, "-P", __file__, *(argv or sys.argv[1:])]),
                              env=env).returncode
    bundle = args.bundle.resolve()
    with tempfile.TemporaryDirectory(prefix="pdgs-scale-bench-") as d:
        tmp = Path(d)
        (tmp / "seq").mkdir()
        print(f"{args.jobs} pdgs-play jobs of {bundle.name} ({os.cpu_count()} cores)", file=sys.stderr)
        sequential(bundle, 1, tmp / "seq", warm=True)  # the first run of the day fills the file caches: not timed
        seq = sequential(bundle, args.jobs, tmp / "seq")
        rows = [("sequential, no Ray", None, seq)]
        for workers in (1, 2):
            start, wall = on_ray(bundle, args.jobs, workers, tmp)
            rows.append((f"pdgs-batch, {workers} worker node(s) x 1 CPU", start, wall))
    print("| run | cluster start s | wall s | jobs/hour | vs sequential |")
    print("|---|---|---|---|---|")
    for name, start, wall in rows:
        print(f"| {name} | {'-' if start is None else f'{start:.1f}'} | {wall:.1f} | {3600 * args.jobs / wall:.0f} "
              f"| {seq / wall:.2f}x |")
    if not args.skip_serve:
        print("\n| replicas | clients at once | served | held in real time | refused | repeated pictures |")
        print("|---|---|---|---|---|---|")
        for r in (1, 2):
            row = serve_row(bundle, r)
            print(f"| {r} | {row['clients']} | {row['served']} | {row['real_time']} | {row['refused']} | "
                  f"{json.dumps(row['repeated'])} |", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
