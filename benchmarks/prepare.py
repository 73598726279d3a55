"""Benchmark of the whole `pdgs-prepare` run in video frames per second, with the time of each stage.

    .venv/bin/python benchmarks/prepare.py [--video ../shared/data/video/hdtf_katiehill_8s.mp4] [--size 512]

Prints one table: per stage its seconds, frames/s if it were alone, and its share of the total."""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

SHARED = Path(os.environ.get("PDGS_SHARED_DATA", Path(__file__).resolve().parents[2] / "shared" / "data"))


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--video", default=str(SHARED / "video" / "hdtf_katiehill_8s.mp4"))
    p.add_argument("--audio", default=None)
    p.add_argument("--transcript", default=None)
    p.add_argument("--size", type=int, default=512)
    p.add_argument("--max-seconds", type=float, default=None)
    args = p.parse_args(argv)
    if not Path(args.video).is_file():
        print(f"benchmark skipped: {args.video} not found", file=sys.stderr)
        return 0
    from pdgs.trainer.prepare.config import PrepareConfig
    from pdgs.trainer.prepare.pipeline import STAGE_NAMES, STAGES, prepare
    background = {s.name for s in STAGES if s.background}
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        prepare(args.video, Path(tmp) / "ds", PrepareConfig(size=args.size, max_seconds=args.max_seconds),
                audio=args.audio, transcript=args.transcript, progress=False, log=lambda m: None)
        total = time.perf_counter() - t0
        root = Path(tmp) / "ds"
        n = json.loads((root / "dataset.json").read_text())["n_frames"]
        secs = {s: json.loads((root / "stages" / f"{s}.json").read_text())["seconds"] for s in STAGE_NAMES}
    print(f"pdgs-prepare on {Path(args.video).name}: {n} frames at {args.size}x{args.size}, "
          f"{os.cpu_count()} CPU cores")
    print(f"{'stage':<10} {'seconds':>8} {'frames/s':>9} {'share':>6}  (share of the wall time)")
    for s in STAGE_NAMES:
        fps = n / secs[s] if secs[s] > 0 else float("inf")
        note = "  in a second process, beside the stages after it" if s in background else ""
        print(f"{s:<10} {secs[s]:8.2f} {fps:9.1f} {secs[s] / total:6.1%}{note}")
    serial = sum(v for k, v in secs.items() if k not in background)
    print(f"{'total':<10} {total:8.2f} {n / total:9.1f} {'100%':>6}  (wall; serial stages {serial:.2f} s)")
    print(f"dominant stage: {max(secs, key=secs.get)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
