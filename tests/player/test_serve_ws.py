"""`pdgs-serve`'s WebSocket protocol without a browser (issue 13, parts 1 and 7): a client that sends
the text of its speech first gets the phones aligned to it (the TTS case); garbage and empty
messages are logged and dropped while the session goes on; a client that vanishes mid-stream
frees the server for the next one."""

from __future__ import annotations

import asyncio
import json
import struct
import time

import numpy as np
import pytest

from pdgs.features import load_audio
from pdgs.player.gpu.context import adapter_available

from media import SPEECH

pytestmark = pytest.mark.skipif(not adapter_available(), reason="no wgpu adapter (install mesa-vulkan-drivers)")


def _pcm(audio: np.ndarray) -> bytes:
    return (np.clip(audio, -1, 1) * 32767).astype("<i2").tobytes()


async def _speak(port: int, audio: np.ndarray, text: str | None, junk: bool) -> tuple[dict, list[int]]:
    """One session: [the text,] the audio in 20 ms messages [with junk among them], "end"; -> the
    stats message and the frame indices received."""
    import aiohttp

    async with aiohttp.ClientSession() as s, s.ws_connect(f"http://127.0.0.1:{port}/ws") as ws:
        ready = json.loads((await ws.receive(timeout=20)).data)
        assert ready["type"] == "ready"
        if text is not None:
            await ws.send_str(json.dumps({"type": "text", "text": text}))
        pcm = _pcm(audio)
        for i in range(0, len(pcm), 640):
            await ws.send_bytes(pcm[i:i + 640])
            if junk and i == 640 * 20:
                await ws.send_str("hello?")
                await ws.send_bytes(b"")
                await ws.send_bytes(b"\x01")  # half a sample
                await ws.send_str('{"type": "text", "text": 5}')
        await ws.send_str("end")
        frames = []
        while True:
            msg = await ws.receive(timeout=120)
            if msg.type == aiohttp.WSMsgType.BINARY:
                frames.append(struct.unpack_from("<I", msg.data)[0])
            elif msg.type == aiohttp.WSMsgType.TEXT:
                stats = json.loads(msg.data)
                if stats["type"] == "stats":
                    return stats, frames
            else:
                raise AssertionError(f"the session ended without stats ({msg.type})")


@pytest.mark.parametrize("text", [None, "Peter Piper picked a peck of pickled peppers."])
def test_a_session_with_or_without_text_survives_junk_messages(text, serving):
    audio = load_audio(SPEECH / "peter.flac")[: 16000 * 2]
    stats, frames = asyncio.run(_speak(serving.port, audio, text, junk=True))
    assert frames == list(range(len(frames))) and len(frames) >= 50  # every frame of the 2 s, in order
    assert stats["frames"] == len(frames) and "error" not in stats
    if text is None:
        assert stats["phones"] == "recognised"
    else:  # 2 s of the sentence: its first words aligned ("Peter Piper picked a ...")
        assert stats["phones"] == "text" and stats["words_aligned"] >= 3
    dropped = [ln for ln in serving.log if "dropped a message" in ln]
    assert len(dropped) == 2, serving.log  # "hello?" and the text message without text


def test_a_client_that_vanishes_mid_stream_frees_the_server(serving):
    import aiohttp

    async def vanish():
        s = aiohttp.ClientSession()
        ws = await s.ws_connect(f"http://127.0.0.1:{serving.port}/ws")
        assert json.loads((await ws.receive(timeout=20)).data)["type"] == "ready"
        await ws.send_bytes(_pcm(load_audio(SPEECH / "peter.flac")[:16000]))
        await asyncio.sleep(0.5)
        s.connector._close()  # the connection drops: no "end", no close handshake

    async def next_client() -> str:
        async with aiohttp.ClientSession() as s, s.ws_connect(f"http://127.0.0.1:{serving.port}/ws") as ws:
            return json.loads((await ws.receive(timeout=20)).data)["type"]

    asyncio.run(vanish())
    for _ in range(40):
        got = asyncio.run(next_client())
        if got == "ready":
            break
        time.sleep(0.25)
    assert got == "ready"


def test_a_session_repeats_the_last_picture_when_the_renderer_falls_behind(tiny_bundle):
    """A CPU renderer slower than real time: a frame later than the lookahead plus --max-lag behind
    its sound shows the last picture (with its own sound) instead of being rendered, so the lag
    stays bounded; frames on time are rendered."""
    from pdgs.player.serve import Server, Session

    server = Server(tiny_bundle[1], pose_mode="still", max_lag_s=0.2)
    sent = []
    session = Session(server, lambda i, rgb, samples: sent.append((i, rgb, samples)), lambda: None)
    v = server.bundle.num_vertices
    pose = server.bundle.reference_pose
    session.loop.clock.start = time.perf_counter()  # frame 0 is due 40 ms from now: on time
    session._write(0, np.zeros((v, 3), np.float32), pose, np.zeros(640, np.float32))
    session.loop.clock.start = time.perf_counter() - 5.0  # frame 1 is 5 s late: repeated
    session._write(1, np.full((v, 3), 0.01, np.float32), pose, np.ones(640, np.float32))
    session.loop.clock.start = time.perf_counter() - 0.04 * 3  # frame 2 on time again: rendered
    session._write(2, np.full((v, 3), 0.01, np.float32), pose, np.ones(640, np.float32))
    assert [i for i, _, _ in sent] == [0, 1, 2] and session.skipped == 1
    assert sent[1][1] is sent[0][1] and sent[2][1] is not sent[0][1]
    assert sent[1][2].max() == 1.0  # the repeated picture carries the late frame's own sound
