"""Live load benchmark: N simulated clients against one `pdgs-serve`, each sending speech over the
WebSocket in real time (16 kHz PCM in 40 ms messages) with client rendering (`/ws?render=client`: the
server computes phones, features and the ONNX motion, the page would draw): how many sessions stay in
real time, and the server's memory per session.

    .venv/bin/python -P benchmarks/serve_load.py [BUNDLE] [--sessions 1 2 4 6] [--seconds 8]

A session is in real time when the p95 of its frames' delay (a frame's motion received minus its own
last sample sent) is within the lookahead + the phone delay + 250 ms (the bundle's, from the closing
stats). RSS: the server's VmRSS at rest, and its peak during the round, per session. The clients run
in this process (asyncio); the server in its own, pinned to nothing: both share this machine's cores.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
SPEECH = [REPO / "tests" / "fixtures" / "speech" / f for f in ("peter.flac", "mother.flac")]


def rss_mb(pid: int) -> float:
    with open(f"/proc/{pid}/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    return 0.0


def speech_pcm(seconds: float) -> bytes:
    from pdgs.features import load_audio

    audio = np.concatenate([load_audio(p) for p in SPEECH])
    from pdgs.timebase import SAMPLE_RATE

    audio = np.tile(audio, int(np.ceil(seconds * SAMPLE_RATE / len(audio))))[: int(seconds * SAMPLE_RATE)]
    return (np.clip(audio, -1, 1) * 32767).astype("<i2").tobytes()


async def client(port: int, pcm: bytes, start_at: float) -> dict:
    import aiohttp

    from pdgs.player import motion_frames

    sent, received, stats = {}, {}, None
    async with aiohttp.ClientSession() as s, s.ws_connect(f"http://127.0.0.1:{port}/ws?render=client") as ws:
        ready = json.loads((await ws.receive(timeout=60)).data)
        if ready["type"] != "ready":
            return {"refused": ready}
        await asyncio.sleep(max(0.0, start_at - time.perf_counter()))

        async def send():
            t0 = time.perf_counter()
            for k, i in enumerate(range(0, len(pcm), 1280)):
                await asyncio.sleep(max(0.0, t0 + 0.04 * k - time.perf_counter()))
                await ws.send_bytes(pcm[i:i + 1280])
                sent[k] = time.perf_counter()
            await ws.send_str("end")

        sender = asyncio.create_task(send())
        while True:
            msg = await ws.receive(timeout=120)
            if msg.type == aiohttp.WSMsgType.BINARY:
                received[motion_frames.decode(msg.data).index] = (time.perf_counter(), len(msg.data))
            elif msg.type == aiohttp.WSMsgType.TEXT:
                m = json.loads(msg.data)
                if m["type"] == "stats":
                    stats = m
            else:
                break
        await sender
    delay = np.array([1000 * (received[k][0] - sent[k]) for k in sent if k in received])
    return {"delay_ms": delay, "stats": stats, "bytes": float(np.mean([b for _, b in received.values()]))}


async def round_of(port: int, n: int, pcm: bytes) -> list[dict]:
    start = time.perf_counter() + 1.0
    return await asyncio.gather(*(client(port, pcm, start + 0.013 * i) for i in range(n)))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("bundle", nargs="?", default=str(REPO / "exported_models" / "obama"))
    ap.add_argument("--sessions", type=int, nargs="+", default=[1, 2, 4, 6])
    ap.add_argument("--seconds", type=float, default=8.0)
    args = ap.parse_args(argv)
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    proc = subprocess.Popen([sys.executable, "-P", "-m", "pdgs.player.serve", args.bundle, "--port", str(port),
                             "--pose", "still", "--max-sessions", str(max(args.sessions))],
                            stderr=subprocess.PIPE, text=True)
    for line in proc.stderr:
        if "http://" in line:
            break
    threading.Thread(target=lambda: [None for _ in proc.stderr], daemon=True).start()
    pcm = speech_pcm(args.seconds)
    rows = []
    try:
        time.sleep(2.0)
        base = rss_mb(proc.pid)
        for n in args.sessions:
            peak = [base]
            done = threading.Event()

            def watch(done=done, peak=peak):
                while not done.is_set():
                    peak[0] = max(peak[0], rss_mb(proc.pid))
                    time.sleep(0.2)

            threading.Thread(target=watch, daemon=True).start()
            results = asyncio.run(round_of(port, n, pcm))
            done.set()
            served = [r for r in results if "delay_ms" in r]
            bounds = [r["stats"]["latency_ms"]["lookahead_ms"] + r["stats"]["latency_ms"]["phones_commit_ms"] + 250
                      for r in served]
            p95 = [float(np.percentile(r["delay_ms"], 95)) for r in served]
            in_time = sum(p <= b for p, b in zip(p95, bounds, strict=True))
            rows.append((n, len(served), in_time, np.median(p95), max(p95), bounds[0] if bounds else 0,
                         (peak[0] - base) / max(1, len(served)), served[0]["bytes"] if served else 0))
            print(f"{n} sessions: {in_time} of {len(served)} in real time, p95 delays {np.round(p95)} ms",
                  file=sys.stderr, flush=True)
            time.sleep(2.0)
    finally:
        proc.terminate()
        proc.wait(timeout=30)
    print(f"\n{Path(args.bundle).name}, {args.seconds:g} s of speech per client, client rendering; server RSS at rest "
          f"{base:.0f} MB\n")
    print("| sessions | served | in real time | p95 delay ms (median, worst) | bound ms | RSS per session MB "
          "| bytes per frame |")
    print("|---|---|---|---|---|---|---|")
    for n, served, ok, med, worst, bound, rss, nbytes in rows:
        print(f"| {n} | {served} | {ok} | {med:.0f}, {worst:.0f} | {bound:.0f} | {rss:.0f} | {nbytes:.0f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
