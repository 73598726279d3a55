"""Real-time playback in a window (rendercanvas + glfw on the player's wgpu device), in sync with
the sound: the frame shown is the one the audio clock is in (frame t from t * 40 ms); frames the
GPU cannot make in time are skipped, never played late."""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Callable

import numpy as np

from pdgs.errors import PdgsError
from pdgs.pixels import to_rgb8
from pdgs.timebase import SAMPLE_RATE


class _Clock:
    """Seconds of audio played: the sound device's when there is one, else the wall clock."""

    def __init__(self, audio: np.ndarray, rate: int, log):
        self._sd = None
        self._latency = 0.0
        try:
            import sounddevice as sd  # raises OSError when the PortAudio library is missing
        except (ImportError, OSError) as exc:
            print(f"pdgs-play: warning: no sound ({exc}); playing silently", file=log)
        else:
            try:
                sd.query_devices(kind="output")
                self._sd = sd
            except (sd.PortAudioError, ValueError) as exc:
                print(f"pdgs-play: warning: no sound output device ({exc}); playing silently", file=log)
        self._audio, self._rate = audio, rate
        self._start: float | None = None

    def start(self) -> None:
        if self._sd is not None:
            self._sd.play(self._audio, self._rate)
            self._latency = float(getattr(self._sd.get_stream(), "latency", 0.0) or 0.0)
        self._start = time.perf_counter()

    def now(self) -> float:
        return 0.0 if self._start is None else time.perf_counter() - self._start - self._latency

    def stop(self) -> None:
        if self._sd is not None:
            self._sd.stop()


def check_display() -> None:
    """PdgsError (one line) when there is no display to open a window on."""
    if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        raise PdgsError("--window needs a display (DISPLAY is not set): use --out or --frames, "
                        "or run under xvfb-run")


class FrameWindow:
    """A rendercanvas + glfw window on the player's wgpu device that shows RGB frames: show(rgb)
    keeps the frame, present() (inside the draw callback) copies it to the window's texture,
    nearest-neighbour when a window manager resized it. `canvas` for request_draw / close, `loop`
    to run."""

    def __init__(self, width: int, height: int, title: str, max_fps: float, device):
        check_display()
        try:
            import wgpu
            from rendercanvas.glfw import RenderCanvas, loop
        except ImportError as exc:
            raise PdgsError(f"--window needs rendercanvas and glfw ({exc}): pip install rendercanvas glfw") from None
        from pdgs.player.gpu.context import get_adapter

        try:
            self.canvas = RenderCanvas(size=(width, height), title=title, update_mode="continuous",
                                       max_fps=max_fps, vsync=False)
        except RuntimeError as exc:  # glfw cannot open the display
            raise PdgsError(f"cannot open a window: {exc}") from None
        self.loop = loop
        self.device = device
        self._ctx = self.canvas.get_context("wgpu")
        fmt = self._ctx.get_preferred_format(get_adapter())
        self._ctx.configure(device=device, format=fmt,
                            usage=wgpu.TextureUsage.RENDER_ATTACHMENT | wgpu.TextureUsage.COPY_DST)
        self._bgra = fmt.startswith("bgra")
        self._size = (width, height)
        self._pixels = np.full((height, width, 4), 255, np.uint8)

    def show(self, rgb8: np.ndarray) -> None:
        self._pixels[..., :3] = rgb8[..., ::-1] if self._bgra else rgb8

    def present(self) -> None:
        width, height = self._size
        tex = self._ctx.get_current_texture()
        w, h = tex.size[0], tex.size[1]
        out = self._pixels
        if (w, h) != (width, height):  # a window manager resized us: nearest-neighbour to fit
            out = out[np.arange(h) * height // h][:, np.arange(w) * width // w]
        self.device.queue.write_texture({"texture": tex}, np.ascontiguousarray(out),
                                        {"bytes_per_row": 4 * w, "rows_per_image": h}, (w, h, 1))


def play_window(render_frame: Callable[[int], np.ndarray], num_frames: int, width: int, height: int,
                audio: np.ndarray, fps: float, title: str = "pdgs-play", log=sys.stderr, device=None,
                rate: int = SAMPLE_RATE) -> dict:
    """Show frames 0..num_frames-1 of render_frame(t) -> [H, W, 3] float in real time.
    -> {"shown", "skipped", "seconds"}."""
    from pdgs.player.gpu.context import get_device

    window = FrameWindow(width, height, title, 2 * fps, device or get_device())
    clock = _Clock(audio, rate, log)

    def show(t: int) -> None:
        window.show(to_rgb8(render_frame(t)))

    # Frame 0 before the sound starts: the first render also compiles the pipelines.
    show(0)
    state = {"t": 0, "shown": 1, "skipped": 0, "started": False}

    def draw():
        if not state["started"]:
            clock.start()
            state["started"] = True
        t = int(clock.now() * fps)
        if t >= num_frames:
            window.canvas.close()
            return
        if t > state["t"]:
            state["skipped"] += t - state["t"] - 1
            show(t)
            state["t"] = t
            state["shown"] += 1
        window.present()

    window.canvas.request_draw(draw)
    start = time.perf_counter()
    try:
        window.loop.run()
    finally:
        clock.stop()
    return {"shown": state["shown"], "skipped": state["skipped"], "seconds": time.perf_counter() - start}
