"""`pdgs-batch MANIFEST --out DIR [--address auto|HOST:PORT|ray://HOST:PORT]`: run a manifest's prepare,
train, export, play and eval items as Ray tasks (docs/scale.md); a re-run skips what is finished."""

from __future__ import annotations

import argparse
import logging
import os
import sys
import time
from pathlib import Path

from pdgs.errors import PdgsError, error_line, exit_code_of
from pdgs.scale.manifest import Item, Manifest, load_manifest
from pdgs.scale.progress import Progress, Status
from pdgs.scale.ray_waits import AGENT_WAIT, set_defaults
from pdgs.scale.work import (
    COMMANDS,
    SUMMARY,
    command_args,
    fingerprints,
    finished,
    output_path,
    read_record,
    state_path,
)

EXIT_ITEMS_FAILED = 1  # the manifest was read and run, but some items failed (the table says which)
# A GPU-less cluster's needs: training and evaluation take whole cores (torch), the rest one core.
CPU_DEFAULTS = {"prepare": 1, "train": 1, "export": 1, "play": 1, "eval": 1}
# Where the cluster has GPUs: a whole one per training; the player's wgpu renders share one (Vulkan
# does not honour CUDA_VISIBLE_DEVICES, so the share only limits how many run at once).
GPU_DEFAULTS = {"train": 1.0, "eval": 0.5, "play": 0.25}


def import_ray():
    try:
        import ray
    except ImportError:
        raise PdgsError("pdgs-batch needs Ray: pip install 'pdgs[scale]' (setup.sh installs it)") from None
    return ray


def resources_for(item: Item, manifest: Manifest, cluster: dict) -> dict[str, float]:
    """num_cpus / num_gpus / memory of the item's task: the kind's default for this cluster, then the
    manifest's [resources.KIND], then the item's own resources table."""
    res = {"num_cpus": float(CPU_DEFAULTS[item.kind])}
    if cluster.get("GPU", 0) > 0 and item.kind in GPU_DEFAULTS:
        res["num_gpus"] = GPU_DEFAULTS[item.kind]
    res.update(manifest.defaults.get(item.kind, {}))
    res.update(item.resources)
    for key, have in (("num_cpus", cluster.get("CPU", 0)), ("num_gpus", cluster.get("GPU", 0))):
        if res.get(key, 0) > have:
            # Ray would wait for such a node forever (an autoscaler may add one: docs/scale.md)
            print(f"pdgs-batch: warning: {item.id} asks for {key}={res[key]:g}, the cluster has {have:g} now",
                  file=sys.stderr)
    if "memory" in res:
        res["memory"] = int(res["memory"])
    return res


def _check_reachable(address: str) -> None:
    """A HOST:PORT or ray://HOST:PORT that nothing listens on fails here at once: ray.init would retry
    for minutes."""
    import socket

    if address == "auto":
        return
    hostport = address.removeprefix("ray://")
    host, _, port = hostport.rpartition(":")
    if not host or not port.isdigit():
        raise PdgsError(f"--address must be auto, HOST:PORT or ray://HOST:PORT, got {address!r}")
    try:
        socket.create_connection((host.strip("[]"), int(port)), timeout=10).close()
    except OSError as exc:
        raise PdgsError(f"cannot connect to the Ray cluster at {address} ({exc.strerror or exc})") from None


def _connect(ray, address: str | None, num_cpus: int | None) -> str:
    quiet = {"logging_level": logging.WARNING, "log_to_driver": False}
    if address is None:
        set_defaults(AGENT_WAIT)
        ray.init(num_cpus=num_cpus or os.cpu_count() or 1, include_dashboard=False,
                 object_store_memory=128 * 2**20, **quiet)
        return "local"
    if num_cpus is not None:
        raise PdgsError("--num-cpus is for the local Ray only (a cluster's nodes say their own with ray start)")
    _check_reachable(address)
    try:
        ray.init(address=address, **quiet)
    except (ConnectionError, RuntimeError, ValueError) as exc:
        raise PdgsError(f"cannot connect to the Ray cluster at {address} ({error_line(exc)})") from None
    return address


def _run(args: argparse.Namespace) -> int:
    manifest = load_manifest(args.manifest)
    out = Path(args.out).resolve()
    ray = import_ray()
    fps = fingerprints(manifest, out)
    order = manifest.order()
    statuses = [Status(i, manifest.items[i].kind, str(output_path(out, manifest.items[i]))) for i in order]
    progress = Progress(statuses, quiet=args.quiet)
    for i in order:
        rec = finished(out, manifest.items[i], fps[i])
        if rec is not None:
            st = progress.items[i]
            st.state, st.attempt, st.seconds = "skipped", rec.get("attempt", 1), rec.get("seconds")
            st.resumed, st.host, st.log = rec.get("resumed", False), rec.get("host"), rec.get("log")
    out.mkdir(parents=True, exist_ok=True)
    todo = [i for i in order if progress.items[i].state == "waiting"]
    address = "none"
    cluster: dict = {}
    if todo:
        address = _connect(ray, args.address, args.num_cpus)
        try:
            cluster = {k: v for k, v in ray.cluster_resources().items() if k in ("CPU", "GPU", "memory")}
            progress.say(f"{len(todo)} item(s) to run on Ray ({address}: {cluster.get('CPU', 0):g} CPU, "
                         f"{cluster.get('GPU', 0):g} GPU), {len(order) - len(todo)} finished before")
            _schedule(ray, manifest, out, fps, todo, progress, cluster)
        finally:
            ray.shutdown()
    else:
        progress.say("every item finished in an earlier run with the same inputs: nothing to run")
    progress.write_summary(out / SUMMARY, str(Path(args.manifest).resolve()), address, cluster)
    print(progress.table())
    print(f"summary: {out / SUMMARY}")
    return 0 if all(s.state in ("done", "skipped") for s in progress.items.values()) else EXIT_ITEMS_FAILED


def _schedule(ray, manifest: Manifest, out: Path, fps: dict, todo: list[str], progress: Progress,
              cluster: dict) -> None:
    """Submit each item once its dependencies are finished; follow the tasks until none is left."""
    from pdgs.scale.runner import run_item

    remote = ray.remote(run_item)
    running: dict = {}  # ObjectRef -> id
    pending = list(todo)
    while pending or running:
        for i in list(pending):
            item = manifest.items[i]
            states = [progress.items[d].state for d in item.deps]
            if any(s in ("failed", "blocked") for s in states):
                bad = next(d for d in item.deps if progress.items[d].state in ("failed", "blocked"))
                st = progress.items[i]
                why = "failed" if progress.items[bad].state == "failed" else "was blocked"
                st.state, st.error = "blocked", f"needs {bad}, which {why}"
                pending.remove(i)
                progress.say(f"{i}: blocked ({st.error})")
            elif all(s in ("done", "skipped") for s in states):
                res = resources_for(item, manifest, cluster)
                spec = {"id": i, "kind": item.kind, "command": COMMANDS[item.kind],
                        "args": command_args(manifest, item, out), "out": str(out),
                        "output": str(output_path(out, item)), "fingerprint": fps[i],
                        "threads": res.get("num_cpus", 1)}
                ref = remote.options(**res, max_retries=item.retries, retry_exceptions=False,
                                     name=f"pdgs-{item.kind}:{i}").remote(spec)
                running[ref] = i
                pending.remove(i)
                progress.items[i].state = "queued"
                progress.items[i].submitted = time.time()
        if not running:
            continue
        ready, _ = ray.wait(list(running), num_returns=1, timeout=1.0)
        for i in running.values():  # a task has started (again) when its runner wrote a new started record
            st = progress.items[i]
            rec = read_record(state_path(out, i, "started.json"))
            if rec and rec.get("started", 0) >= st.submitted and rec.get("attempt", 1) != st.attempt:
                retry = st.state == "running"
                st.state, st.started, st.attempt = "running", time.monotonic(), rec.get("attempt", 1)
                progress.say(f"{i}: {'retried after its worker was lost' if retry else 'running'} ({st.kind}"
                             + (", resumed from its checkpoint" if rec.get("resumed") else "")
                             + (f", attempt {st.attempt}" if st.attempt > 1 else "") + f", on {rec.get('host')})")
        progress.tick()
        for ref in ready:
            i = running.pop(ref)
            st = progress.items[i]
            st.started = None
            try:
                result = ray.get(ref)
            except Exception as exc:  # the task itself was lost past its retries (node gone, worker crashed)
                st.state, st.error = "failed", f"Ray task lost: {error_line(exc).splitlines()[0][:300]}"
            else:
                st.state, st.attempt, st.resumed = result["state"], result["attempt"], result["resumed"]
                st.seconds, st.host, st.log, st.error = result["seconds"], result["host"], result["log"], \
                    result.get("error")
            progress.say(f"{i}: {st.state}" + (f" ({st.error})" if st.error else f" -> {st.output}"))


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="pdgs-batch", description=__doc__.splitlines()[0])
    ap.add_argument("manifest", help="a TOML manifest of items (docs/scale.md; examples/batch.toml)")
    ap.add_argument("--out", required=True,
                    help="the folder every output goes to: OUT/ID per item; a path every Ray worker sees "
                         "(shared storage on a cluster)")
    ap.add_argument("--address", metavar="auto|HOST:PORT|ray://HOST:PORT",
                    help="a running Ray cluster (auto: the one `ray start` made on this machine); "
                         "default: start a local Ray for this run")
    ap.add_argument("--num-cpus", type=int, metavar="N", help="the local Ray's CPUs (default: all of them)")
    ap.add_argument("--quiet", action="store_true", help="no progress lines (the table is still printed)")
    return ap


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    if args.num_cpus is not None and args.num_cpus < 1:
        print(f"pdgs-batch: error: --num-cpus must be at least 1, got {args.num_cpus}", file=sys.stderr)
        return 2
    return exit_code_of("pdgs-batch", _run, args, interrupted="interrupted; run it again to go on")


if __name__ == "__main__":
    raise SystemExit(main())
