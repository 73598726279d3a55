"""pdgs-serve's WebRTC transport (aiortc, optional): the browser's microphone arrives as an audio
track, the avatar goes back as a video track and an audio track carrying exactly the samples of
each frame, with matching timestamps (90 kHz video, 16 kHz audio), so the browser's jitter buffer
keeps them in sync. A data channel "control" carries "end" and the text messages from the page
(serve.Session.control) and the final stats back.

Signalling: the page POSTs its offer to /offer as JSON {"sdp", "type"} and gets the answer, or 409
{"type": "busy"} while another client is served (server.Server owns the one-session rule)."""

from __future__ import annotations

import asyncio
import fractions
import json

import numpy as np

from pdgs.timebase import FPS, SAMPLE_RATE

VIDEO_CLOCK = 90000


def available() -> bool:
    try:
        import aiortc  # noqa: F401
        import av  # noqa: F401
    except ImportError:
        return False
    return True


def tracks():
    """-> (FrameTrack, SoundTrack) classes (defined here so that aiortc is imported only when used)."""
    import av
    from aiortc import MediaStreamTrack
    from aiortc.mediastreams import MediaStreamError

    class FrameTrack(MediaStreamTrack):
        """Rendered frames [H, W, 3] uint8 put by the session; None ends the track."""

        kind = "video"

        def __init__(self):
            super().__init__()
            self.queue: asyncio.Queue = asyncio.Queue()

        async def recv(self):
            item = await self.queue.get()
            if item is None:
                self.stop()
                raise MediaStreamError
            index, rgb = item
            frame = av.VideoFrame.from_ndarray(np.ascontiguousarray(rgb), format="rgb24")
            frame.pts = index * (VIDEO_CLOCK // FPS)
            frame.time_base = fractions.Fraction(1, VIDEO_CLOCK)
            return frame

    class SoundTrack(MediaStreamTrack):
        """Each frame's own samples [640] float32, sent as two 20 ms s16 frames."""

        kind = "audio"

        def __init__(self):
            super().__init__()
            self.queue: asyncio.Queue = asyncio.Queue()
            self._pending: list = []

        async def recv(self):
            if not self._pending:
                item = await self.queue.get()
                if item is None:
                    self.stop()
                    raise MediaStreamError
                index, samples = item
                pcm = (np.clip(samples, -1.0, 1.0) * 32767.0).astype(np.int16)
                half = pcm.size // 2
                self._pending = [(index * pcm.size, pcm[:half]), (index * pcm.size + half, pcm[half:])]
            pts, pcm = self._pending.pop(0)
            frame = av.AudioFrame.from_ndarray(pcm[None, :], format="s16", layout="mono")
            frame.sample_rate = SAMPLE_RATE
            frame.pts = pts
            frame.time_base = fractions.Fraction(1, SAMPLE_RATE)
            return frame

    return FrameTrack, SoundTrack


async def answer(server, offer: dict) -> tuple[dict, object]:
    """Set up a peer connection for one client's offer; -> (answer JSON, the RTCPeerConnection).
    The session starts with the connection and ends on "end", on the microphone track's end or on
    a closed / failed connection; server.busy is released then."""
    import av
    from aiortc import RTCPeerConnection, RTCSessionDescription
    from aiortc.mediastreams import MediaStreamError

    from pdgs.player.serve import Session

    loop = asyncio.get_running_loop()
    pc = RTCPeerConnection()
    FrameTrack, SoundTrack = tracks()
    video, sound = FrameTrack(), SoundTrack()
    control = {"channel": None}
    finished = asyncio.Event()

    def emit(index, rgb, samples):  # from the worker thread
        loop.call_soon_threadsafe(video.queue.put_nowait, (index, rgb))
        loop.call_soon_threadsafe(sound.queue.put_nowait, (index, samples))

    session = Session(server, emit, lambda: loop.call_soon_threadsafe(finished.set), offer.get("text") or None)

    async def consume(track):
        resampler = av.AudioResampler(format="s16", layout="mono", rate=SAMPLE_RATE)
        try:
            while True:
                frame = await track.recv()
                for f in resampler.resample(frame):
                    session.feed(f.to_ndarray().tobytes())
        except MediaStreamError:
            pass
        finally:
            session.end()

    @pc.on("track")
    def on_track(track):
        if track.kind == "audio":
            asyncio.ensure_future(consume(track))

    @pc.on("datachannel")
    def on_channel(channel):
        control["channel"] = channel

        @channel.on("message")
        def on_message(message):
            if isinstance(message, str):
                session.control(message)

    @pc.on("connectionstatechange")
    async def on_state():
        if pc.connectionState in ("failed", "closed"):
            session.end()

    async def run():
        try:
            await finished.wait()
            await asyncio.to_thread(session.thread.join)
            for q in (video.queue, sound.queue):
                q.put_nowait(None)
            channel = control["channel"]
            if channel is not None and channel.readyState == "open":
                channel.send(json.dumps(session.stats()))
                await asyncio.sleep(0.5)  # let the last frames and the stats leave
        finally:
            await pc.close()
            server.busy = False

    pc.addTrack(video)
    pc.addTrack(sound)
    await pc.setRemoteDescription(RTCSessionDescription(sdp=offer["sdp"], type=offer["type"]))
    await pc.setLocalDescription(await pc.createAnswer())
    session.thread.start()
    asyncio.ensure_future(run())
    return {"sdp": pc.localDescription.sdp, "type": pc.localDescription.type}, pc
