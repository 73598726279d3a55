"""pdgs-serve with client rendering (issue 46): a page with WebGPU gets motion frames, one without (or
asking ?render=server) server video; several client sessions run at once; a client that floods
audio is held back and cut off beside well-behaved ones, which finish; garbage is dropped and
logged; a client that vanishes frees its session."""

from __future__ import annotations

import asyncio
import json
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import chromium, have_chromium

from pdgs.features import load_audio
from pdgs.player import motion_frames
from pdgs.player.gpu.context import adapter_available

REPO = Path(__file__).resolve().parents[2]
OBAMA = REPO / "exported_models" / "obama"
PETER = REPO / "tests" / "fixtures" / "speech" / "peter.flac"
MAX_SESSION_S = 4.0

pytestmark = [pytest.mark.skipif(not adapter_available(), reason="pdgs-serve makes its GPU player at start"),
              pytest.mark.skipif(not (OBAMA / "bundle.json").exists(), reason="the shipped obama bundle is not here")]


@pytest.fixture(scope="module")
def served():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    proc = subprocess.Popen([sys.executable, "-P", "-m", "pdgs.player.serve", str(OBAMA), "--port", str(port),
                             "--pose", "still", "--max-session-seconds", str(MAX_SESSION_S)],
                            stderr=subprocess.PIPE, text=True)
    log: list[str] = []
    for line in proc.stderr:
        log.append(line)
        if "http://" in line:
            break
    else:
        pytest.fail(f"pdgs-serve did not start (exit {proc.wait()}): {''.join(log)}")
    threading.Thread(target=lambda: log.extend(proc.stderr), daemon=True).start()
    yield port, log
    proc.terminate()
    proc.wait(timeout=30)


def _pcm(seconds: float) -> bytes:
    audio = load_audio(PETER)[: int(16000 * seconds)]
    return (np.clip(audio, -1, 1) * 32767).astype("<i2").tobytes()


async def _client(port: int, pcm: bytes, realtime: bool, junk: bool = False) -> dict:
    """One client-rendered session: the audio in 40 ms messages (paced in real time, or all at once),
    "end"; -> {"frames": [MotionFrame], "texts": [JSON messages]}."""
    import aiohttp

    out = {"frames": [], "texts": []}
    async with aiohttp.ClientSession() as s, s.ws_connect(f"http://127.0.0.1:{port}/ws?render=client") as ws:
        ready = json.loads((await ws.receive(timeout=30)).data)
        out["texts"].append(ready)
        if ready["type"] != "ready":
            return out

        async def send():
            for i in range(0, len(pcm), 1280):
                await ws.send_bytes(pcm[i:i + 1280])
                if junk and i == 1280 * 10:
                    await ws.send_str("hello?")
                if realtime:
                    await asyncio.sleep(0.04)
            await ws.send_str("end")

        sender = asyncio.create_task(send())
        while True:
            msg = await ws.receive(timeout=120)
            if msg.type == aiohttp.WSMsgType.BINARY:
                out["frames"].append(motion_frames.decode(msg.data))
            elif msg.type == aiohttp.WSMsgType.TEXT:
                out["texts"].append(json.loads(msg.data))
            else:
                break
        sender.cancel()
    return out


def test_client_sessions_get_motion_frames_and_a_flood_is_cut_off_beside_them(served):
    port, log = served

    async def run():
        return await asyncio.gather(_client(port, _pcm(2.0), True, junk=True), _client(port, _pcm(2.0), True),
                                    _client(port, _pcm(2.5) * 4, False))

    good, other, flood = asyncio.run(run())
    for session in (good, other):
        stats = session["texts"][-1]
        assert stats["type"] == "stats" and stats["render"] == "client" and "error" not in stats, stats
        frames = session["frames"]
        assert len(frames) == stats["frames"] >= 50  # 2 s of speech: every frame's motion came
        assert [f.index for f in frames] == list(range(len(frames)))
        assert all(f.samples is not None and f.samples.size == 640 and f.deform.shape == (478, 3) for f in frames)
        assert stats["bytes_per_frame"] == motion_frames.frame_bytes(478, samples=640)
        assert max(float(np.abs(f.deform).max()) for f in frames) > 0  # the face moves
    assert any(t["type"] == "error" and "cut off" in t["message"] for t in flood["texts"]), flood["texts"]
    assert len(flood["frames"]) < 25 * MAX_SESSION_S + 25  # never more than its limit's worth, after a hold
    assert any("dropped a message" in line and "hello?" in line for line in log)
    assert any("a client was cut off" in line for line in log)


def test_a_vanished_client_frees_its_session_and_a_bad_mode_is_refused(served):
    import aiohttp

    port, _ = served

    async def vanish():
        async with aiohttp.ClientSession() as s:
            ws = await s.ws_connect(f"http://127.0.0.1:{port}/ws?render=client")
            await ws.receive(timeout=30)
            await ws.send_bytes(_pcm(0.5))
            async with s.get(f"http://127.0.0.1:{port}/info") as r:
                during = (await r.json())["client_sessions"]
            await ws.close()  # mid-stream, no "end"
        async with aiohttp.ClientSession() as s, s.ws_connect(f"http://127.0.0.1:{port}/ws?render=bogus") as ws:
            bad = json.loads((await ws.receive(timeout=30)).data)
        return during, bad

    during, bad = asyncio.run(vanish())
    assert during == 1
    assert bad == {"type": "error", "message": "render must be server or client, got 'bogus'"}
    import urllib.request

    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/info", timeout=10) as r:
            if json.load(r)["client_sessions"] == 0:
                break
        time.sleep(0.5)
    else:
        raise AssertionError("the vanished client's session was not freed")


@pytest.mark.skipif(not have_chromium(), reason="needs chromium, chromedriver and selenium")
@pytest.mark.parametrize("webgpu, query, want", [(True, "", "client"), (True, "?render=server", "server"),
                                                 (False, "", "server")])
def test_the_page_renders_where_it_can_and_falls_back_to_server_video(served, webgpu, query, want):
    port, _ = served
    driver = chromium(webgpu=webgpu)
    try:
        driver.get(f"http://127.0.0.1:{port}/{query}")
        got = driver.execute_async_script("chooseRender().then(arguments[0], (e) => arguments[0]('error ' + e))")
        assert got == want
    finally:
        driver.quit()
