"""Run inside a loopback-only namespace by test_faults.py: a head and a one-CPU worker node, pdgs-batch
on MANIFEST against them; the worker node is killed (SIGKILL to its raylet and everything under it)
once the training has written a checkpoint, and its replacement is killed while the render writes its
temporary mp4; a third node finishes. Writes what happened to RESULT (JSON).

    python -P fault_scenario.py MANIFEST OUT RESULT"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

from pdgs.scale.local_cluster import LocalCluster

TIMEOUT_S = 600


def wait_for(condition, proc, what: str) -> None:
    end = time.monotonic() + TIMEOUT_S
    while not condition():
        if proc.poll() is not None:
            raise RuntimeError(f"pdgs-batch ended (status {proc.returncode}) before {what}")
        if time.monotonic() > end:
            raise TimeoutError(f"{what}: not reached in {TIMEOUT_S} s")
        time.sleep(0.05)


def main(manifest: str, out: str, result: str) -> int:
    out_dir = Path(out)
    report: dict = {"kills": []}
    with LocalCluster(head_cpus=0) as cluster:
        node = cluster.add_worker(1)
        code = "import sys\nfrom pdgs.scale.batch import main\nsys.exit(main(sys.argv[1:]))"
        cmd = [sys.executable, "-P", "-c", code, manifest, "--out", out, "--address", cluster.address]
        log = open(out_dir.parent / "batch.stderr", "w")  # noqa: SIM115 (closed below)
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=log, text=True)
        try:
            ckpt = out_dir / "avatar" / "checkpoint.pt"
            wait_for(ckpt.is_file, proc, "the training's first checkpoint")
            report["kills"].append({"during": "train", "processes": cluster.kill_node(node)})
            node = cluster.add_worker(1, wait=False)

            def rendering() -> bool:
                return any(p.stat().st_size > 0 for p in out_dir.glob(".peter.mp4.*.partial"))

            wait_for(rendering, proc, "the render's temporary mp4")
            report["kills"].append({"during": "play", "processes": cluster.kill_node(node)})
            time.sleep(0.5)
            report["mp4_after_kill"] = (out_dir / "peter.mp4").exists()
            cluster.add_worker(1, wait=False)
            stdout, _ = proc.communicate(timeout=TIMEOUT_S)
            report.update(returncode=proc.returncode, stdout=stdout)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
            log.close()
    Path(result).write_text(json.dumps(report, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main(*sys.argv[1:4]))
