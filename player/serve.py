"""`pdgs-serve BUNDLE [--host 127.0.0.1] [--port 8765]`: a local web page where the browser sends its
microphone (or an audio file it plays) and gets the avatar back as it speaks, frames and sound.

Transport: one WebSocket per client (`/ws`). The browser sends binary messages of 16 kHz mono s16le
samples, as they are captured, and the text message "end" when it has no more; a client that
knows what its audio says (a TTS) sends {"type": "text", "text": "..."} before that audio, and the
phones come from aligning the text instead of recognising them (pdgs.phonemes.text_live). The server runs
the live path (player.live_play.LiveLoop, as `pdgs-play --live`) and sends back one binary message
per frame:

    uint32 LE frame index | uint32 LE JPEG byte length | JPEG | 640 x int16 LE: the frame's samples

so the page shows each frame with exactly its own 40 ms of sound (sync by construction). A page
that renders in the browser (WebGPU: `/ws?render=client`) gets each frame's motion instead, a binary
motion frame with the same samples (player/motion_frames.py), and draws it with the same shaders
(`/shaders.json`, the avatar from `/avatar.json` + `/avatar.bin`, the modules from `/web/`); such
sessions need no server GPU, so any number run side by side while the CPU keeps them in real time
(player/live_capacity.py); a client's audio that comes faster than real time is held back. Text
messages (JSON) carry the status: {"type": "ready", "lookahead_ms", "width", "height", "render"},
{"type": "busy"}, {"type": "stats", "frames", "latency_ms", "render", "bytes_per_frame"},
{"type": "error", "message"} (a client cut off). With aiortc installed the page uses WebRTC instead
(POST /offer with {sdp, type} and optionally "text", what the audio will say; player/webrtc.py:
the microphone as an audio track, the avatar as video and audio tracks) and keeps the WebSocket
as the fallback. One server-rendered session at a time (the GPU renders for one): a second gets
{"type": "busy"} (WebSocket) or 409 (offer); a disconnect ends its session and frees everything.
Bound to 127.0.0.1 unless --host says otherwise."""

from __future__ import annotations

import argparse
import asyncio
import json
import queue
import struct
import sys
import threading
import time
from importlib import resources

import numpy as np

from pdgs.errors import PdgsError, exit_code_of
from pdgs.player import motion_frames
from pdgs.player.live_capacity import MAX_SESSION_S, Capacity, Throttle
from pdgs.player.live_play import heard
from pdgs.timebase import FPS

JPEG_QUALITY = 85
# a session's frames may lag their audio by the lookahead plus this; later ones repeat the last
# picture (with their own sound) instead of being rendered, so a slow renderer keeps real time
MAX_LAG_S = 0.4


# the modules a live page may load from /web/ (package data, player/web/)
WEB_MODULES = ("gpu.js", "sort.js", "posing.js", "renderer.js", "avatar.js", "motion.js", "clock.js", "player.js",
               "live.js")


def _page() -> bytes:
    return resources.files("pdgs.player").joinpath("web/index.html").read_bytes()


def frame_message(index: int, rgb: np.ndarray, samples: np.ndarray) -> bytes:
    """The WebSocket frame message: index, JPEG length, JPEG, the frame's 640 samples (int16 LE)."""
    import cv2

    ok, jpeg = cv2.imencode(".jpg", rgb[:, :, ::-1], [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])
    pcm = (np.clip(samples, -1.0, 1.0) * 32767.0).astype("<i2").tobytes()
    return struct.pack("<II", index, len(jpeg)) + jpeg.tobytes() + pcm


class Session:
    """One client's live playback in a worker thread: samples in through `feed` (int16 LE bytes),
    `end()` when there are no more; every frame out through emit(index, rgb [H, W, 3] uint8,
    samples [640] float32) and done() at the end, both called from the worker thread."""

    def __init__(self, server: Server, emit, done, text: str | None = None, render: str = "server"):
        from pdgs.player.live import LiveMotion
        from pdgs.player.live_play import LiveLoop

        self.server = server
        self.queue: queue.Queue = queue.Queue()
        from pdgs.player.live import make_phones

        live = LiveMotion(server.bundle, phones=make_phones(server.phone_delay_s, text), pose_mode=server.pose_mode,
                          phone_delay_s=server.phone_delay_s)
        self.loop = LiveLoop(live, stall_s=server.stall_s)
        self._emit, self._done = emit, done
        self._last: np.ndarray | None = None  # the last rendered picture
        self.render = render  # "server": JPEG pictures; "client": motion frames the page draws
        self.bytes_sent = 0
        self.frames_sent = 0
        self.throttle = Throttle(max_seconds=server.max_session_s)
        self.aborted = False
        self.client_stats: dict | None = None  # a client-rendering page's own report (pictures drawn, ...)
        self.throttled_s = 0.0  # how long its audio was held back for coming faster than real time
        self.skipped = 0
        self.error: BaseException | None = None
        self.thread = threading.Thread(target=self._run, daemon=True)

    def feed(self, pcm: bytes) -> None:
        if len(pcm) >= 2:
            self.queue.put(heard(np.frombuffer(pcm[: len(pcm) // 2 * 2], "<i2").astype(np.float32) / 32768.0))

    def abort(self) -> None:
        """End the session now (a client cut off): its worker stops at its next frame."""
        self.aborted = True
        self.end()

    def falling_behind(self) -> bool:
        """Whether this session's recent frames (the last second's) left later than their sound's
        lookahead + phone delay + 250 ms (the real-time bound of docs/live.md)."""
        from pdgs.player.live_capacity import BEHIND_SLACK_S

        recent = list(self.loop.behind_s[-FPS:])
        if len(recent) < FPS // 2:
            return False
        bound = self._allowed_behind_s() - self.server.max_lag_s + BEHIND_SLACK_S
        return float(np.percentile(recent, 95)) > bound

    def end(self) -> None:
        self.queue.put(None)

    def control(self, message: str) -> bool:
        """A text message from the client: "end" (no more samples; -> False), or JSON {"type":
        "text", "text": "..."}: what the samples sent after it say (the TTS case: they are aligned
        to it). Anything else is logged and dropped; -> True (the session goes on)."""
        if message == "end":
            self.end()
            return False
        try:
            msg = json.loads(message)
            if isinstance(msg, dict) and msg.get("type") == "client_stats":  # what a rendering page drew
                self.client_stats = {k: v for k, v in msg.items() if k != "type" and isinstance(v, int | float)}
                return True
            if not (isinstance(msg, dict) and msg.get("type") == "text" and isinstance(msg.get("text"), str)):
                raise ValueError
        except ValueError:
            print(f"pdgs-serve: dropped a message that is neither \"end\" nor {{\"type\": \"text\"}}: "
                  f"{message[:60]!r}", file=sys.stderr)
            return True
        self.queue.put(msg["text"])
        return True

    def _write(self, index, deform, pose, samples, torso=None) -> None:
        from pdgs.pixels import to_rgb8

        if self.aborted:
            raise PdgsError("cut off")
        if self.render == "client":  # the page draws it: the motion and the sound go out as they are
            self._emit(index, motion_frames.encode(index, deform, pose, torso, samples, self.server.encoding), None)
            return
        start = self.loop.clock.start
        behind = 0.0 if start is None else time.perf_counter() - start - (index + 1) / FPS
        if self._last is not None and behind > self._allowed_behind_s():
            # the renderer cannot keep up (a CPU renderer): this frame shows the last picture, with its
            # own sound, so the lag stays bounded instead of growing
            self.skipped += 1
        else:
            self._last = to_rgb8(self.server.player.frame(deform, pose, torso))
        self._emit(index, self._last, samples)

    def _allowed_behind_s(self) -> float:
        """How far behind its audio's schedule a frame is still rendered: the lookahead's wait and
        the phones' delay (the text aligner's bound, or the recogniser's commit delay) are part of
        every frame's lag, then --max-lag."""
        live = self.loop.live
        return max(live.lookahead / FPS, live.phoneme_lookahead / FPS + live.phones.max_delay_s) + self.server.max_lag_s

    def stats(self) -> dict:
        """The session's closing message: frames, latency (live_play.latency_summary), any error."""
        from pdgs.player.live_play import latency_summary

        phones = self.loop.live.phones
        out = {"type": "stats", "frames": len(self.loop.rest), "latency_ms": latency_summary(self.loop),
               "phones": "text" if hasattr(phones, "push_text") else "recognised", "repeated_pictures": self.skipped,
               "render": self.render, "bytes_per_frame": self.bytes_sent / max(1, self.frames_sent),
               "throttled_s": round(self.throttled_s, 3)}
        if self.client_stats is not None:
            out["client"] = self.client_stats
        if hasattr(phones, "words_final"):
            out["words_aligned"] = phones.words_final
        if self.error is not None:
            out["error"] = str(self.error)
        return out

    def _run(self) -> None:
        try:
            self.loop.run(self, self._write)
        except BaseException as exc:  # reported to the client and the log; the server goes on
            self.error = exc
        finally:
            self._done()


class Server:
    """The bundle, its GPU player (made once) and the one-session lock."""

    def __init__(self, bundle_path, pose_mode: str = "loop", stall_s: float | None = None,
                 phone_delay_s: float | None = None, max_lag_s: float = MAX_LAG_S, max_sessions: int | None = None,
                 encoding: int = motion_frames.FLOAT32, max_session_s: float | None = None):
        from pdgs.player.bundle import load_bundle
        from pdgs.player.live_play import STALL_S
        from pdgs.player.play import BundlePlayer

        self.bundle = load_bundle(bundle_path)
        self.player = BundlePlayer(self.bundle)
        self.player.warm()  # the first session's first frame would wait ~1 s on the pipelines
        self.pose_mode = pose_mode
        self.stall_s = STALL_S if stall_s is None else stall_s
        self.phone_delay_s = phone_delay_s
        self.max_lag_s = max_lag_s
        self.busy = False
        self.sessions = 0
        self.capacity = Capacity(max_sessions)
        self.encoding = encoding
        self.max_session_s = MAX_SESSION_S if max_session_s is None else max_session_s
        self._assets: dict[str, bytes] = {}

    def asset(self, name: str) -> bytes:
        """shaders.json, avatar.json, avatar.bin (made once, from the installed package and the bundle)."""
        from pdgs.player import web_assets

        if name not in self._assets:
            if name == "shaders.json":
                self._assets[name] = web_assets.shader_manifest_bytes()
            else:
                doc, blob = web_assets.encode_avatar(*web_assets.bundle_scene(self.bundle))
                self._assets.update({"avatar.json": doc, "avatar.bin": blob})
        return self._assets[name]

    def app(self):
        from aiohttp import web

        app = web.Application()
        app.router.add_get("/", self._index)
        app.router.add_get("/ws", self._ws)
        app.router.add_get("/info", self._info)
        app.router.add_get("/web/{name}", self._module)
        for name in ("shaders.json", "avatar.json", "avatar.bin"):
            app.router.add_get(f"/{name}", self._asset)
        app.router.add_post("/offer", self._offer)
        self._peers = set()
        return app

    async def _info(self, request):
        from aiohttp import web

        from pdgs.player import webrtc

        cam = self.bundle.camera
        return web.json_response({"name": self.bundle.root.name, "width": cam.width, "height": cam.height,
                                  "lookahead_ms": 40 * self.bundle.lookahead, "webrtc": webrtc.available(),
                                  "busy": self.busy, "client_sessions": self.capacity.active,
                                  "client_capacity": self.capacity.admits()})

    async def _module(self, request):
        from aiohttp import web

        name = request.match_info["name"]
        if name not in WEB_MODULES:
            raise web.HTTPNotFound()
        data = resources.files("pdgs.player").joinpath("web", name).read_bytes()
        return web.Response(body=data, content_type="text/javascript")

    async def _asset(self, request):
        from aiohttp import web

        name = request.path.lstrip("/")
        data = await asyncio.to_thread(self.asset, name)
        kind = "application/json" if name.endswith(".json") else "application/octet-stream"
        return web.Response(body=data, content_type=kind)

    async def _offer(self, request):
        from aiohttp import web

        from pdgs.player import webrtc

        if not webrtc.available():
            return web.json_response({"type": "error", "message": "WebRTC needs aiortc (pip install aiortc)"},
                                     status=501)
        try:
            offer = await request.json()
            if not isinstance(offer, dict) or "sdp" not in offer or "type" not in offer or not isinstance(
                    offer.get("text", ""), str):
                raise ValueError
        except ValueError:
            return web.json_response({"type": "error", "message": "expected JSON {sdp, type[, text]}"}, status=400)
        if self.busy:
            return web.json_response({"type": "busy", "message": "another client is being served"}, status=409)
        self.busy = True
        self.sessions += 1
        try:
            reply, pc = await webrtc.answer(self, offer)
        except Exception as exc:  # a malformed offer: this client's problem, not the server's
            self.busy = False
            return web.json_response({"type": "error", "message": f"bad offer ({exc})"}, status=400)
        self._peers.add(pc)
        pc.on("connectionstatechange", lambda: self._peers.discard(pc) if pc.connectionState == "closed" else None)
        return web.json_response(reply)

    async def _index(self, request):
        from aiohttp import web

        return web.Response(body=_page(), content_type="text/html")

    async def _ws(self, request):
        from aiohttp import WSMsgType, web

        ws = web.WebSocketResponse(max_msg_size=1 << 20)
        await ws.prepare(request)
        render = request.query.get("render", "server")
        if render not in ("server", "client"):
            message = f"render must be server or client, got {render!r}"
            await ws.send_str(json.dumps({"type": "error", "message": message}))
            await ws.close()
            return ws
        if render == "server" and self.busy:
            await ws.send_str(json.dumps({"type": "busy", "message": "another client is being served"}))
            await ws.close()
            return ws
        if render == "client" and not self.capacity.admits():
            await ws.send_str(json.dumps({"type": "busy", "message": self.capacity.refusal()}))
            await ws.close()
            return ws
        if render == "server":
            self.busy = True
        self.sessions += 1
        loop = asyncio.get_running_loop()
        outbox: asyncio.Queue = asyncio.Queue()

        def emit(index, picture, samples) -> None:  # from the worker thread
            data = picture if samples is None else frame_message(index, picture, samples)
            loop.call_soon_threadsafe(outbox.put_nowait, data)

        session = Session(self, emit, lambda: loop.call_soon_threadsafe(outbox.put_nowait, None), render=render)
        if render == "client":
            self.capacity.add(session)
        cam = self.bundle.camera
        await ws.send_str(json.dumps({"type": "ready", "lookahead_ms": 40 * self.bundle.lookahead,
                                      "width": cam.width, "height": cam.height,
                                      "name": self.bundle.root.name, "render": render}))
        session.thread.start()

        async def read():  # the client's samples; "end", a close or a lost connection ends the session
            try:
                async for msg in ws:
                    if msg.type == WSMsgType.BINARY:
                        n = len(msg.data) // 2
                        refusal = session.throttle.refusal(n)
                        if refusal:
                            print(f"pdgs-serve: a client was cut off: {refusal}", file=sys.stderr)
                            await ws.send_str(json.dumps({"type": "error", "message": refusal}))
                            session.abort()
                            break
                        wait = session.throttle.wait_s(n, time.perf_counter())
                        if wait:  # ahead of real time: this client's reads wait (TCP holds it back)
                            session.throttled_s += wait
                            await asyncio.sleep(wait)
                        session.feed(msg.data)
                    elif msg.type == WSMsgType.TEXT and not session.control(msg.data):
                        break
            finally:
                session.end()

        reader = asyncio.create_task(read())
        try:
            while (data := await outbox.get()) is not None:  # frames until the worker is done
                if not ws.closed:
                    await ws.send_bytes(data)
                    session.bytes_sent += len(data)
                    session.frames_sent += 1
            if not ws.closed:
                await ws.send_str(json.dumps(session.stats()))
                await ws.close()
        finally:
            session.end()
            reader.cancel()
            await asyncio.to_thread(session.thread.join)
            if session.error is not None:
                print(f"pdgs-serve: session ended by an error: {session.error}", file=sys.stderr)
            if render == "server":
                self.busy = False
            else:
                self.capacity.remove(session)
        return ws


def serve(bundle_path, host: str = "127.0.0.1", port: int = 8765, pose_mode: str = "loop",
          phone_delay_s: float | None = None, max_lag_s: float = MAX_LAG_S, max_sessions: int | None = None,
          encoding: str = "float32", max_session_s: float | None = None) -> None:
    try:
        from aiohttp import web
    except ImportError:
        raise PdgsError("pdgs-serve needs aiohttp (pip install aiohttp)") from None
    if not 0.0 <= max_lag_s <= 60.0:
        raise PdgsError(f"--max-lag must be between 0 and 60 s, got {max_lag_s}")
    if max_sessions is not None and max_sessions < 1:
        raise PdgsError(f"--max-sessions must be at least 1, got {max_sessions}")
    if max_session_s is not None and max_session_s <= 0:
        raise PdgsError(f"--max-session-seconds must be positive, got {max_session_s}")
    server = Server(bundle_path, pose_mode, phone_delay_s=phone_delay_s, max_lag_s=max_lag_s, max_sessions=max_sessions,
                    encoding={"float32": motion_frames.FLOAT32, "float16": motion_frames.FLOAT16}[encoding],
                    max_session_s=max_session_s)

    async def main():
        runner = web.AppRunner(server.app())
        await runner.setup()
        site = web.TCPSite(runner, host, port)
        try:
            await site.start()
        except OSError as exc:
            raise PdgsError(f"cannot listen on {host}:{port} ({exc.strerror})") from None
        print(f"pdgs-serve: {server.bundle.root.name} on http://{host}:{port}/ (Ctrl-C to stop)", file=sys.stderr,
              flush=True)
        await asyncio.Event().wait()

    asyncio.run(main())


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="pdgs-serve", description=__doc__.splitlines()[0])
    ap.add_argument("bundle", help="avatar bundle folder (pdgs-export output)")
    ap.add_argument("--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1: this machine only)")
    ap.add_argument("--port", type=int, default=8765, help="port (default 8765)")
    ap.add_argument("--pose", choices=("loop", "still"), default="loop", help="head motion, as pdgs-play")
    ap.add_argument("--phone-delay", type=float, metavar="S", default=None,
                    help="how far behind the newest sample a recognised phone is final (default 0.1 s; "
                         "with text, a word 0.2 s)")
    ap.add_argument("--max-lag", type=float, metavar="S", default=MAX_LAG_S,
                    help=f"frames later than the lookahead plus S behind their sound repeat the last picture "
                         f"instead of being rendered (default {MAX_LAG_S} s; a large value renders every frame)")
    ap.add_argument("--max-sessions", type=int, metavar="N", default=None,
                    help="client-rendered live sessions at most (default: as many as the CPU keeps in real time)")
    ap.add_argument("--motion-encoding", choices=("float32", "float16"), default="float32",
                    help="the deformation in client-rendered sessions' motion frames (float16: half the bytes)")
    ap.add_argument("--max-session-seconds", type=float, metavar="S", default=None,
                    help=f"audio one session may send; more is cut off (default {MAX_SESSION_S:g} s)")
    args = ap.parse_args(argv)
    return exit_code_of("pdgs-serve", serve, args.bundle, args.host, args.port, args.pose, args.phone_delay,
                        args.max_lag, args.max_sessions, args.motion_encoding, args.max_session_seconds,
                        interrupted="stopped")


if __name__ == "__main__":
    raise SystemExit(main())
