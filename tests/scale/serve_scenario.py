"""Run inside a loopback-only namespace by test_serve_ray.py: pdgs-serve on Ray Serve with 2 replicas of
one session each; two clients at once (beyond one replica's room), then one replica killed in the middle
of a session and a new client. Writes what each client saw to RESULT (JSON).

    python -P serve_scenario.py BUNDLE SPEECH.flac RESULT"""

from __future__ import annotations

import asyncio
import json
import logging
import os
import signal
import sys

import numpy as np

from pdgs.scale.local_cluster import free_port
from pdgs.scale.ray_waits import AGENT_WAIT, SERVE_WAITS, set_defaults
from pdgs.scale.serve_app import HEADER, build

CHUNK = 1600  # 0.1 s of 16 kHz samples a message
SCENARIO_TIMEOUT_S = 600  # the clients' part, once the replicas are up


def speech(path: str) -> bytes:
    from pdgs.player.speech import load_speech_audio

    samples = np.asarray(load_speech_audio(path), np.float32)
    return (np.clip(samples, -1, 1) * 32767).astype("<i2").tobytes()


async def client(url: str, pcm: bytes, started: asyncio.Event | None = None, pace_s: float = 0.1,
                 ready: asyncio.Event | None = None, seen: dict | None = None) -> dict:
    """One live session: -> the replica, the messages' types, frames, and how it ended. `ready` is set
    at its "ready" message, `started` at its fifth frame."""
    import aiohttp

    seen = {} if seen is None else seen  # filled as the session goes (the caller may read it meanwhile)
    seen.update({"frames": 0, "texts": [], "replica": None, "closed_without_stats": False})
    t0 = asyncio.get_running_loop().time()
    async with aiohttp.ClientSession() as http, http.ws_connect(url, max_msg_size=1 << 22) as ws:
        seen["replica"] = ws._response.headers.get(HEADER)

        async def send():
            for i in range(0, len(pcm), CHUNK * 2):
                await ws.send_bytes(pcm[i:i + CHUNK * 2])
                await asyncio.sleep(pace_s)
            await ws.send_str("end")

        sender = None
        async for msg in ws:
            if msg.type == aiohttp.WSMsgType.TEXT:
                doc = json.loads(msg.data)
                seen["texts"].append(doc["type"])
                if doc["type"] == "ready":
                    seen["ready_s"] = asyncio.get_running_loop().time() - t0
                    if ready is not None:
                        ready.set()
                    sender = asyncio.create_task(send())
                if doc["type"] in ("stats", "busy", "error"):
                    seen[doc["type"]] = doc
            elif msg.type == aiohttp.WSMsgType.BINARY:
                seen["frames"] += 1
                if started is not None and seen["frames"] == 5:
                    started.set()
            else:
                break
        if sender is not None:
            sender.cancel()
    seen["closed_without_stats"] = "stats" not in seen
    return seen


async def scenario(pcm: bytes, port: int, kill) -> dict:
    url = f"ws://127.0.0.1:{port}/ws?render=server"
    out: dict = {}
    # a second client while the first one's session runs: its replica is full, the other has room
    first_ready = asyncio.Event()
    first = asyncio.create_task(client(url, pcm, ready=first_ready))
    await first_ready.wait()
    second = await client(url, pcm)
    out["together"] = [await first, second]
    # one replica killed while it holds a session; a new client is then served by the other
    started, seen = asyncio.Event(), {}
    doomed = asyncio.create_task(client(url, pcm, started, seen=seen))
    await started.wait()
    out["killed_replica"] = kill(int(seen["replica"].rsplit(":", 1)[1]))
    out["cut_off"] = await doomed
    out["after"] = await client(url, pcm)
    return out


def main(bundle: str, audio: str, result: str) -> int:
    # pdgs.scale.ray_waits; the proxy's health check too (a loaded machine answers it late)
    set_defaults({**AGENT_WAIT, **SERVE_WAITS, "RAY_SERVE_PROXY_HEALTH_CHECK_TIMEOUT_S": "120"})
    import ray
    from ray import serve

    for attempt in range(3):  # Ray gives a node 30 s to register, which a loaded machine can miss
        try:
            ray.init(num_cpus=2, include_dashboard=False, logging_level=logging.WARNING, log_to_driver=False)
            break
        except Exception:  # noqa: BLE001 (Ray raises a bare Exception there)
            ray.shutdown()
            if attempt == 2:
                raise
    try:
        port = free_port()
        import ray.serve._private.api as serve_api

        serve_api.HTTP_PROXY_TIMEOUT = 600  # Serve waits 60 s for its proxy, less than a loaded 2-core machine takes
        serve.start(http_options={"host": "127.0.0.1", "port": port})
        serve.run(build({"bundle": bundle, "replicas": 2, "sessions_per_replica": 1, "queued": 4,
                         "num_cpus": 0.5}),
                  name="pdgs-serve", route_prefix="/")

        def kill(pid: int) -> str:
            """SIGKILL the replica process that holds the running session (from its x-pdgs-replica)."""
            os.kill(pid, signal.SIGKILL)
            return str(pid)

        out = asyncio.run(asyncio.wait_for(scenario(speech(audio), port, kill), SCENARIO_TIMEOUT_S))
        with open(result, "w") as f:
            json.dump(out, f, indent=1)
    finally:
        serve.shutdown()
        ray.shutdown()
    return 0


if __name__ == "__main__":
    raise SystemExit(main(*sys.argv[1:4]))
