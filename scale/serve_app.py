"""pdgs-serve replicated on Ray Serve: N replicas, each holding live sessions exactly as one pdgs-serve
does (player/serve.py's own server runs inside each replica, on a private loopback port); Serve's
proxy sends each new WebSocket to a replica with room (max_ongoing_requests = sessions per replica).

    serve run pdgs.scale.serve_app:build bundle=exported_models/obama replicas=2
    python -m pdgs.scale.serve_app BUNDLE --replicas 2 [--address auto] [--port 8000]

A replica that dies takes only its own sessions: their WebSockets close without the closing stats
message, and a client that connects again is sent to a live replica (Serve also starts a new one).
docs/scale.md has the cluster side."""

# No `from __future__ import annotations` here: FastAPI reads the endpoints' annotations (WebSocket,
# Request) as objects, and those are imported inside make_deployment, where a string would not resolve.
import argparse
import asyncio
import os
import sys
import threading
import time

from pdgs.errors import PdgsError, exit_code_of

HEADER = "x-pdgs-replica"  # the replica a response or WebSocket came from (tests, load balancer logs)
PROXIED = ("/", "/info", "/shaders.json", "/avatar.json", "/avatar.bin")


class LocalServer:
    """player/serve.py's Server and its aiohttp app, on 127.0.0.1 and a free port, in a thread with
    its own event loop: the replica reaches it as any browser reaches pdgs-serve."""

    def __init__(self, bundle: str, max_sessions: int | None = None):
        from aiohttp import web

        from pdgs.player.serve import Server

        self.server = Server(bundle, max_sessions=max_sessions)
        self.loop = asyncio.new_event_loop()
        started = threading.Event()
        self.port = 0

        async def start():
            runner = web.AppRunner(self.server.app())
            await runner.setup()
            site = web.TCPSite(runner, "127.0.0.1", 0)
            await site.start()
            self.port = site._server.sockets[0].getsockname()[1]
            started.set()

        def run():
            self.loop.run_until_complete(start())
            self.loop.run_forever()

        threading.Thread(target=run, daemon=True, name="pdgs-serve").start()
        if not started.wait(60):
            raise RuntimeError("pdgs-serve did not start in its replica")

    def url(self, path: str, scheme: str = "http") -> str:
        return f"{scheme}://127.0.0.1:{self.port}{path}"


async def relay_websocket(websocket, local: LocalServer, client, name: str) -> None:
    """Bytes both ways between a browser's WebSocket (Starlette's, as Serve hands it over) and this
    replica's pdgs-serve session; either side closing ends both."""
    import aiohttp
    from starlette.websockets import WebSocketDisconnect

    upstream = await client.ws_connect(local.url("/ws", "ws"), params=dict(websocket.query_params),
                                       max_msg_size=1 << 22)
    await websocket.accept(headers=[(HEADER.encode(), name.encode())])

    async def to_server():
        try:
            while True:
                msg = await websocket.receive()
                if msg["type"] == "websocket.disconnect":
                    break
                if msg.get("bytes") is not None:
                    await upstream.send_bytes(msg["bytes"])
                elif msg.get("text") is not None:
                    await upstream.send_str(msg["text"])
        except (WebSocketDisconnect, RuntimeError):
            pass

    reader = asyncio.create_task(to_server())
    try:
        async for msg in upstream:
            if msg.type == aiohttp.WSMsgType.BINARY:
                await websocket.send_bytes(msg.data)
            elif msg.type == aiohttp.WSMsgType.TEXT:
                await websocket.send_text(msg.data)
            else:
                break
        await websocket.close()
    except (WebSocketDisconnect, RuntimeError):  # the browser went away first
        pass
    finally:
        reader.cancel()
        await upstream.close()


def make_deployment(replicas: int, sessions_per_replica: int, num_gpus: float, num_cpus: float, queued: int = 1):
    """The Serve deployment class (built here so that importing this module needs no Ray)."""
    import aiohttp
    from fastapi import FastAPI, Request, WebSocket
    from fastapi.responses import Response
    from ray import serve

    app = FastAPI()

    @serve.deployment(num_replicas=replicas, max_ongoing_requests=sessions_per_replica,
                      max_queued_requests=queued,
                      ray_actor_options={"num_cpus": num_cpus, "num_gpus": num_gpus},
                      health_check_period_s=2, health_check_timeout_s=10)
    @serve.ingress(app)
    class AvatarReplica:
        def __init__(self, bundle: str, max_sessions: int | None = None):
            self.local = LocalServer(bundle, max_sessions)
            self.name = f"{os.uname().nodename}:{os.getpid()}"
            self.session = None

        async def _client(self):
            if self.session is None:
                self.session = aiohttp.ClientSession()
            return self.session

        @app.get("/{path:path}")
        async def get(self, path: str, request: Request):
            path = "/" + path
            if path not in PROXIED and not path.startswith("/web/"):
                return Response(status_code=404)
            client = await self._client()
            async with client.get(self.local.url(path), params=dict(request.query_params)) as r:
                body = await r.read()
                return Response(body, status_code=r.status, media_type=r.headers.get("content-type"),
                                headers={HEADER: self.name})

        @app.websocket("/ws")
        async def ws(self, websocket: WebSocket):
            await relay_websocket(websocket, self.local, await self._client(), self.name)

    return AvatarReplica


def build(args: dict):
    """`serve run pdgs.scale.serve_app:build bundle=PATH [replicas=2] [sessions_per_replica=1]
    [queued=1] [num_gpus=0] [num_cpus=1] [max_sessions=N]`: the application."""
    known = {"bundle", "replicas", "sessions_per_replica", "queued", "num_gpus", "num_cpus", "max_sessions"}
    unknown = sorted(set(args) - known)
    if unknown or "bundle" not in args:
        raise ValueError(f"pdgs.scale.serve_app:build takes bundle=PATH and {sorted(known - {'bundle'})}"
                         + (f", not {unknown[0]!r}" if unknown else ""))
    from pdgs.bundle_format import is_bundle

    bundle = os.path.abspath(args["bundle"])
    if not is_bundle(bundle):
        raise ValueError(f"{bundle}: not an avatar bundle (pdgs-export output)")
    replicas = int(args.get("replicas", 2))
    per = int(args.get("sessions_per_replica", 1))
    queued = int(args.get("queued", 1))
    if replicas < 1 or per < 1 or queued < 1:
        raise ValueError("replicas, sessions_per_replica and queued must be at least 1")
    max_sessions = args.get("max_sessions")
    cls = make_deployment(replicas, per, float(args.get("num_gpus", 0)), float(args.get("num_cpus", 1)), queued)
    return cls.bind(bundle, None if max_sessions is None else int(max_sessions))


def _run(args: argparse.Namespace) -> int:
    try:
        import ray
        from ray import serve
    except ImportError:
        raise PdgsError("the replicated pdgs-serve needs Ray Serve: pip install 'pdgs[scale]'") from None
    try:
        application = build({"bundle": args.bundle, "replicas": args.replicas,
                             "sessions_per_replica": args.sessions_per_replica, "queued": args.queued,
                             "num_gpus": args.num_gpus})
    except ValueError as exc:
        raise PdgsError(str(exc)) from None
    import logging

    if args.address:
        ray.init(address=args.address, logging_level=logging.WARNING, log_to_driver=False)
    else:
        ray.init(num_cpus=args.num_cpus, include_dashboard=False, logging_level=logging.WARNING,
                 log_to_driver=False)
    try:
        serve.start(http_options={"host": args.host, "port": args.port})
        serve.run(application, name="pdgs-serve", route_prefix="/")
        print(f"pdgs-serve on Ray: {args.replicas} replica(s) of {os.path.basename(args.bundle)} on "
              f"http://{args.host}:{args.port}/ (Ctrl-C to stop)", file=sys.stderr, flush=True)
        while True:
            time.sleep(3600)
    finally:
        serve.shutdown()
        ray.shutdown()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m pdgs.scale.serve_app", description=__doc__.splitlines()[0])
    ap.add_argument("bundle", help="avatar bundle folder (pdgs-export output), on every node's storage")
    ap.add_argument("--replicas", type=int, default=2, help="replicas, each a pdgs-serve (default 2)")
    ap.add_argument("--sessions-per-replica", type=int, default=1,
                    help="live sessions a replica holds at once (1: server-rendered, the GPU renders for one)")
    ap.add_argument("--queued", type=int, default=1,
                    help="new clients that wait for a replica with room when all are full; more get HTTP 503")
    ap.add_argument("--num-gpus", type=float, default=0.0, help="GPUs per replica (server rendering: 1)")
    ap.add_argument("--address", help="a running Ray cluster (auto or HOST:PORT); default: a local Ray")
    ap.add_argument("--num-cpus", type=int, default=None, help="the local Ray's CPUs")
    ap.add_argument("--host", default="127.0.0.1", help="Serve's HTTP address (default 127.0.0.1)")
    ap.add_argument("--port", type=int, default=8000, help="Serve's HTTP port (default 8000)")
    return exit_code_of("pdgs-serve", _run, ap.parse_args(argv), interrupted="stopped")


if __name__ == "__main__":
    raise SystemExit(main())
