"""`pdgs-play BUNDLE --live [-] --window`: live playback in a window. The live loop (motion only)
runs in a worker thread and hands each frame's deformation, pose and samples over; the window's
draw callback (the main thread, which owns the GPU presentation) renders the newest frame and drops
older ones it could not show in time (counted as skipped). The sound of stdin input plays beside it
through sounddevice, each frame's own samples as its picture is handed over; a microphone's is not
played back (it would echo)."""

from __future__ import annotations

import queue
import sys
import threading
import time

import numpy as np

from pdgs.pixels import to_rgb8
from pdgs.timebase import FPS, SAMPLE_RATE


class _Speaker:
    """A sounddevice output stream fed sample blocks as they come; silent without a device."""

    def __init__(self, log):
        self._q: queue.Queue = queue.Queue()
        self._rest = np.zeros(0, np.float32)
        self._stream = None
        try:
            import sounddevice as sd
            self._stream = sd.OutputStream(samplerate=SAMPLE_RATE, channels=1, dtype="float32",
                                           callback=self._callback)
            self._stream.start()
        except Exception as exc:  # no PortAudio, no output device
            print(f"pdgs-play: warning: no sound ({exc}); playing silently", file=log)

    def _callback(self, out, frames, time_info, status) -> None:
        buf = self._rest
        while buf.size < frames:
            try:
                buf = np.concatenate([buf, self._q.get_nowait()])
            except queue.Empty:
                break
        n = min(frames, buf.size)
        out[:n, 0] = buf[:n]
        out[n:, 0] = 0.0
        self._rest = buf[n:]

    def play(self, samples: np.ndarray) -> None:
        if self._stream is not None:
            self._q.put(np.asarray(samples, np.float32))

    def close(self) -> None:
        if self._stream is not None:
            self._stream.stop()
            self._stream.close()


def live_window(bundle, loop, open_source, title: str, play_sound: bool, log=sys.stderr) -> dict:
    """Run `loop` (live_play.LiveLoop) in a worker thread on the source `open_source()` returns,
    called once the window and the GPU are set up (the input counts from then on), and show its
    frames in a window until the input ends or the window closes. -> {"shown", "skipped", "seconds"}."""
    from pdgs.player.play import BundlePlayer
    from pdgs.player.window import FrameWindow, check_display

    check_display()  # before the GPU setup
    player = BundlePlayer(bundle)
    player.warm()
    window = FrameWindow(bundle.camera.width, bundle.camera.height, title, 2 * FPS, player.renderer.device)
    frames: queue.Queue = queue.Queue()
    speaker = _Speaker(log) if play_sound else None
    state = {"shown": 0, "skipped": 0, "done": False, "error": None}
    source = open_source()

    def worker():
        try:
            loop.run(source, lambda i, d, p, s, torso=None: frames.put((i, d, p, s, torso)))
        except BaseException as exc:  # shown after the window closes
            state["error"] = exc
        finally:
            state["done"] = True

    def draw():
        latest = None
        while True:
            try:
                item = frames.get_nowait()
            except queue.Empty:
                break
            if latest is not None:
                state["skipped"] += 1
            latest = item
            if speaker is not None:
                speaker.play(item[3])  # every frame's sound, shown or not: the sound never skips
        if latest is not None:
            window.show(to_rgb8(player.frame(latest[1], latest[2], latest[4])))
            state["shown"] += 1
        elif state["done"]:
            window.canvas.close()
            return
        window.present()

    start = time.perf_counter()
    thread = threading.Thread(target=worker, daemon=True)
    thread.start()
    window.canvas.request_draw(draw)
    try:
        window.loop.run()
    finally:
        source.queue.put(None)  # a closed window ends the input
        thread.join(timeout=10)
        if speaker is not None:
            speaker.close()
    if state["error"] is not None:
        raise state["error"]
    return {"shown": state["shown"], "skipped": state["skipped"], "seconds": time.perf_counter() - start}
