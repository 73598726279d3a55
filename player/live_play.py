"""`pdgs-play BUNDLE --live [-]`: the avatar speaks as the speech arrives, from the microphone
(sounddevice) or raw 16 kHz mono s16le PCM on stdin (`--live -`), to a window, an mp4 or frames.

The loop is paced at 25 fps by the wall clock: each tick feeds the samples that arrived, up to the
real-time position (a file piped in plays at its own speed, not faster). When the input stalls
(nothing for `stall_s`), silence is fed in its place so the timeline goes on, and the avatar eases
to its rest face (zero deformation, the closed-lip neutral) within a few frames; speech picks up
where it resumes. A stall's length comes from the samples' arrival times (stamped by the source's
thread, `Heard`), not from when the loop got to them, so a loop that runs behind real time (a
loaded machine) still puts the whole pause on the timeline; a source opens, and "waiting for
speech" is printed, once the player is set up. A pause in the speech itself (player.motion's
pause rule) rests the face the same way: the motion model's own output in silence is not exactly
the rest face. The mp4's audio track is exactly what was fed (the speech and the inserted
silence), so sound and lips stay in sync.

Latency, per frame: from the moment the last sample it depends on (frame t + lookahead's last
feature window, 640 (t + L) + 760 samples) entered the pipeline to the frame being written; the
phone recogniser's commit delay comes on top of that for the tokens (pdgs.phonemes.live)."""

from __future__ import annotations

import math
import queue
import sys
import threading
import time
from array import array
from collections import deque
from typing import NamedTuple

import numpy as np

from pdgs.errors import PdgsError
from pdgs.pauses import (  # as offline
    LONG_PAUSE_FRAMES,
    QUIET_FRAMES,
    SILENCE_FRAMES,
    ease_step,
    frame_levels_db,
    quiet_below,
    silent_token,
)
from pdgs.timebase import FPS, SAMPLE_RATE, SAMPLES_PER_FRAME

STALL_S = 0.25  # no input for this long: silence is fed and the face rests


class Heard(NamedTuple):
    """Samples of a source's queue with when they arrived (time.perf_counter() of the source's
    thread); a bare float32 array in the queue counts as arriving when the loop takes it."""

    samples: np.ndarray  # [n] float32
    at: float


def heard(samples: np.ndarray) -> Heard:
    return Heard(samples, time.perf_counter())


class PcmSource:
    """Raw s16le mono 16 kHz from a binary stream (stdin), read by a thread into a queue of float32
    chunks; None marks the end. A stream that starts with a WAV header is read as WAV when it is
    16 kHz mono 16-bit (the header skipped) and refused otherwise: the queue then carries a
    PdgsError, which LiveLoop.run raises (raw PCM has no header: its rate cannot be checked)."""

    def __init__(self, stream, chunk_samples: int = 320):
        self.queue: queue.Queue = queue.Queue()
        self._stream = stream
        self._chunk = chunk_samples * 2
        self._thread = threading.Thread(target=self._read, daemon=True)
        self._thread.start()

    def _read_some(self, n: int) -> bytes:
        return self._stream.read1(n) if hasattr(self._stream, "read1") else self._stream.read(n)

    def _read(self) -> None:
        rest = b""
        try:
            head = b""
            while len(head) < 12:  # enough to tell a WAV header from samples
                buf = self._read_some(12 - len(head))
                if not buf:
                    break
                head += buf
            rest = skip_wav_header(head, self._read_some) if head[:4] == b"RIFF" and head[8:12] == b"WAVE" else head
            while True:
                buf = self._read_some(self._chunk)
                data = rest + buf
                n = len(data) // 2 * 2
                if n:
                    self.queue.put(heard(np.frombuffer(data[:n], "<i2").astype(np.float32) / 32768.0))
                rest = data[n:]  # half a sample waits for the next read
                if not buf:
                    break
        except PdgsError as exc:
            self.queue.put(exc)
        finally:
            self.queue.put(None)

    def close(self) -> None:
        pass


def skip_wav_header(head: bytes, read) -> bytes:
    """After a stream's first 12 bytes `head` (RIFF....WAVE): read chunks until "data", checking
    the "fmt " chunk is 16 kHz mono 16-bit PCM; -> b"" (the samples follow). PdgsError otherwise."""
    import struct

    def exactly(n: int) -> bytes:
        out = b""
        while len(out) < n:
            buf = read(n - len(out))
            if not buf:
                raise PdgsError("--live -: stdin ended inside its WAV header")
            out += buf
        return out

    fmt = None
    while True:
        cid, size = struct.unpack("<4sI", exactly(8))
        if cid == b"data":
            break
        body = exactly(size + (size & 1))
        if cid == b"fmt ":
            fmt = struct.unpack("<HHIIHH", body[:16])
    if fmt is None:
        raise PdgsError("--live -: stdin's WAV has no fmt chunk before its data")
    tag, channels, rate, _, _, bits = fmt
    if (tag, channels, rate, bits) != (1, 1, SAMPLE_RATE, 16):
        raise PdgsError(f"--live -: stdin is a WAV of {rate} Hz, {channels} channel(s), {bits}-bit"
                        f"{'' if tag == 1 else ' (not PCM)'}; it takes 16 kHz mono 16-bit "
                        f"(ffmpeg -i IN -ar {SAMPLE_RATE} -ac 1 -f s16le -)")
    return b""


class MicrophoneSource:
    """The default input device through sounddevice, 16 kHz mono, 20 ms blocks."""

    def __init__(self):
        try:
            import sounddevice
        except (ImportError, OSError) as exc:
            raise PdgsError(f"--live needs sounddevice and PortAudio for the microphone ({exc}); "
                            "or pipe 16 kHz s16le PCM into `--live -`") from None
        self.queue: queue.Queue = queue.Queue()
        try:
            self._stream = sounddevice.InputStream(samplerate=SAMPLE_RATE, channels=1, dtype="float32",
                                                   blocksize=320, callback=self._callback)
            self._stream.start()
        except Exception as exc:  # PortAudioError: no device, busy device
            raise PdgsError(f"cannot open the microphone ({exc})") from None

    def _callback(self, data, frames, time_info, status) -> None:
        self.queue.put(heard(data[:, 0].copy()))

    def close(self) -> None:
        self._stream.stop()
        self._stream.close()


class LiveClock:
    """Paces the feed: how many samples the pipeline should have had by now (real time, from the
    first sample on), and whether the input is stalled."""

    def __init__(self, stall_s: float = STALL_S):
        self.start: float | None = None
        self.stall_s = stall_s
        self.last_input = 0.0

    def due(self, now: float) -> int:
        return 0 if self.start is None else int((now - self.start) * SAMPLE_RATE)


class LiveLoop:
    """The loop of live playback, independent of where frames go: run(source, write) feeds the
    source's samples through a LiveMotion (player.live) and calls write(frame_index, deform, pose,
    samples_of_frame, torso) for every frame, in order (torso: the frame's torso motion [3] or None).
    Records the per-frame latency and rest state."""

    def __init__(self, live, stall_s: float = STALL_S, realtime: bool = True):
        self.live = live
        self.clock = LiveClock(stall_s)
        self.realtime = realtime
        self.fed = 0  # samples fed
        self._fed_at: deque = deque()  # (samples fed after a push, time of the push)
        self._audio = deque()  # fed samples not yet handed out with their frame
        self._audio_base = 0  # sample index of the first sample in _audio
        self.silent_frames: set[int] = set()  # frames whose samples were inserted silence
        # per frame (float32 arrays: 12 bytes a frame for the three, ~1 MB an hour):
        self.latency_s = array("f")  # from the last sample it depends on to written
        self.behind_s = array("f")  # from its own audio (its last sample) to written
        self.rest = array("f")  # 1 motion, 0 rest face ...
        self.hold = array("f")  # ... 1 the pause face, 0 the closed neutral (pdgs.pauses) ...
        self.silence = array("f")  # ... 1 the silence face in place of the pause face
        self._weight = 1.0  # pdgs.pauses' move weight ...
        self._hold = 1.0  # ... and hold weight (0: the closed neutral of a long pause)
        self._silence = 0.0  # ... and silence weight (1: the silence face of a pause of a second or more)
        self._quiet = 0  # quiet frames in a row
        self._levels: deque = deque(maxlen=30 * FPS)  # the last 30 s of frame levels (dBFS): the speech level

    def _feed(self, x: np.ndarray, inserted: bool, now: float) -> list:
        if inserted:
            first, last = self.fed // SAMPLES_PER_FRAME, (self.fed + x.size - 1) // SAMPLES_PER_FRAME
            self.silent_frames.update(range(first + (self.fed % SAMPLES_PER_FRAME > 0), last + 1))
        self._audio.append(x)
        self.fed += x.size
        self._fed_at.append((self.fed, now))
        return self.live.push(x)

    def _arrival_of(self, sample: int) -> float:
        """When sample `sample` (an index) had been fed (pushes before the frame's own audio are dropped)."""
        for fed, when in self._fed_at:
            if fed > sample:
                return when
        return self._fed_at[-1][1]

    def _forget_before(self, sample: int) -> None:
        while len(self._fed_at) > 1 and self._fed_at[1][0] <= sample:
            self._fed_at.popleft()

    def _frame_audio(self, index: int) -> np.ndarray:
        need = (index + 1) * SAMPLES_PER_FRAME
        buf = np.concatenate(list(self._audio)) if self._audio else np.zeros(0, np.float32)
        lo = index * SAMPLES_PER_FRAME - self._audio_base
        out = np.zeros(SAMPLES_PER_FRAME, np.float32)
        got = buf[max(0, lo):need - self._audio_base]
        out[:got.size] = got
        keep = buf[need - self._audio_base:]
        self._audio = deque([keep]) if keep.size else deque()
        self._audio_base = need
        return out

    def _out(self, frames, write) -> None:
        la = self.live.lookahead
        for f in frames:
            samples = self._frame_audio(f.index)
            level = float(frame_levels_db(samples, 1)[0])
            self._levels.append(level)
            self._quiet = self._quiet + 1 if level < quiet_below(np.array(self._levels)) else 0
            # rest in a stall (inserted silence) and in a pause of the speech itself (voice activity);
            # the pause face, and the closed neutral once the silence is long (pdgs.pauses)
            pause = self._quiet >= QUIET_FRAMES and bool(silent_token([f.token])[0])
            target = 0.0 if f.index in self.silent_frames or pause else 1.0
            self._weight = ease_step(self._weight, target)
            self._hold = ease_step(self._hold, 0.0 if self._quiet >= LONG_PAUSE_FRAMES else 1.0)
            self._silence = ease_step(self._silence, 1.0 if self._quiet >= SILENCE_FRAMES else 0.0)
            self.silent_frames.discard(f.index)
            own = self._arrival_of(min(self.fed, SAMPLES_PER_FRAME * (f.index + 1)) - 1)
            need = self._arrival_of(min(self.fed, SAMPLES_PER_FRAME * (f.index + la) + 760) - 1)
            write(f.index, self.live.model.rest(f.deform, self._weight, self._hold, self._silence), f.pose, samples,
                  f.torso)
            done = time.perf_counter()
            self.latency_s.append(done - need)
            self.behind_s.append(done - own)
            self.rest.append(self._weight)
            self.hold.append(self._hold)
            self.silence.append(self._silence)
            self._forget_before(SAMPLES_PER_FRAME * (f.index + 1))

    def _text(self, text: str, at_sample: int) -> None:
        try:
            self.live.push_text(text, at_sample)
        except PdgsError as exc:  # refused text: the speech goes on with recognised phones
            print(f"pdgs-play: live: text dropped: {exc}", file=sys.stderr)

    def _fill_stall(self, pending: np.ndarray, at: float, write) -> np.ndarray:
        """If the input has been silent for more than stall_s at time `at`: the timeline is filled
        with silence up to `at` less the jitter allowance, in whole frames, after the pending samples
        (due by then). Called as a stall goes on (at = now), and when samples arrive after one (at =
        their arrival), so the whole pause is on the timeline however far behind the loop ran
        meanwhile; -> the pending samples left (none once it filled)."""
        if at - self.clock.last_input <= self.clock.stall_s:
            return pending
        gap = self.clock.due(at) - int(self.clock.stall_s * SAMPLE_RATE) - self.fed - pending.size
        if gap < SAMPLES_PER_FRAME:
            return pending
        if pending.size:  # what came before the stall plays first; it is due (gap > 0)
            self._out(self._feed(pending, False, at), write)
        self._out(self._feed(np.zeros(gap // SAMPLES_PER_FRAME * SAMPLES_PER_FRAME, np.float32), True, at), write)
        return np.zeros(0, np.float32)

    def run(self, source, write, max_seconds: float | None = None) -> None:
        """Feed the source's queue (Heard or bare float32 sample chunks; a str: the text of the
        samples after it; None: the end) at real-time pace and write every frame."""
        pending = np.zeros(0, np.float32)
        ended = False
        while True:
            now = time.perf_counter()
            try:
                while True:
                    chunk = source.queue.get_nowait()
                    if chunk is None:
                        ended = True
                        break
                    if isinstance(chunk, BaseException):  # the source's bad input, in one line
                        raise chunk
                    if isinstance(chunk, str):  # the text of the audio that follows (the TTS case)
                        self._text(chunk, self.fed + pending.size)
                        continue
                    samples, at = (chunk.samples, chunk.at) if isinstance(chunk, Heard) else (chunk, now)
                    if self.clock.start is None:
                        self.clock.start = at
                    elif self.realtime:
                        pending = self._fill_stall(pending, at, write)
                    self.clock.last_input = max(self.clock.last_input, at)
                    pending = np.concatenate([pending, samples])
                    self.live.hear(samples)  # the phones start on it now, the frames wait for its time
            except queue.Empty:
                pass
            due = self.clock.due(now) if self.realtime else self.fed + pending.size
            take = min(pending.size, max(0, due - self.fed))  # never ahead of real time
            if take:
                self._out(self._feed(pending[:take], False, now), write)
                pending = pending[take:]
            if ended and pending.size == 0:
                break
            if self.realtime and self.clock.start is not None and pending.size == 0:  # a stall going on
                self._fill_stall(pending, now, write)
            if max_seconds is not None and self.fed >= max_seconds * SAMPLE_RATE:
                break
            if self.realtime:  # to the next 40 ms tick of the clock (from the first sample on)
                base = self.clock.start if self.clock.start is not None else now
                elapsed = time.perf_counter() - base
                time.sleep(max(0.0, (math.floor(elapsed * FPS) + 1) / FPS - elapsed))
            elif not take:  # as fast as the input comes: wait for it without spinning
                time.sleep(0.005)
        self._out(self.live.flush(), write)


def latency_summary(loop: LiveLoop) -> dict:
    """p50 / p95 / max in ms of both per-frame latencies of a finished loop, the shares of the
    lookahead and of the phone commit delay, and how many frames showed the rest face."""
    live = loop.live
    out = {"lookahead_ms": 1000 * live.lookahead / FPS,
           "phoneme_lookahead_ms": 1000 * live.phoneme_lookahead / FPS,
           "phones_commit_ms": 1000 * getattr(live.phones, "commit_delay_s", 0.0),
           "rest_frames": int(sum(1 for w in loop.rest if w == 0.0))}
    for key, values in (("after_last_input", loop.latency_s), ("behind_own_audio", loop.behind_s)):
        v = np.array(values) * 1000
        if v.size:
            out[key] = {"p50": float(np.percentile(v, 50)), "p95": float(np.percentile(v, 95)), "max": float(v.max())}
    return out


def live_play(bundle_path, source_name: str, output, pose_mode: str = "loop", stall_s: float = STALL_S,
              log=None, max_seconds: float | None = None, commit_delay_s: float | None = None,
              text: str | None = None):
    """Play live input through a bundle. source_name: "-" (PCM on stdin) or "mic". output: an
    output.LiveMp4Output / FramesOutput factory `make(bundle) -> sink`, or "window". text: what the
    input says, aligned as it comes (else its phones are recognised). -> Performance."""
    from pdgs.player.bundle import load_bundle
    from pdgs.player.live import LiveMotion, make_phones
    from pdgs.player.play import BundlePlayer, Performance

    log = sys.stderr if log is None else log
    perf = Performance()
    start = time.perf_counter()
    bundle = load_bundle(bundle_path)
    phones = make_phones(commit_delay_s, text)
    live = LiveMotion(bundle, phones=phones, pose_mode=pose_mode, phone_delay_s=commit_delay_s)
    loop = LiveLoop(live, stall_s=stall_s)
    if output == "window":
        from pdgs.player.live_window import live_window

        def listen():  # once the window and the GPU are set up: samples are stamped from here on
            print(f"pdgs-play: live: lookahead {bundle.lookahead} frames; waiting for speech", file=log)
            return PcmSource(sys.stdin.buffer) if source_name == "-" else MicrophoneSource()

        stats = live_window(bundle, loop, listen, f"pdgs-play --live {bundle.root.name}", source_name == "-", log)
        perf.frames = stats["shown"]
        perf.extra.update(stats)
        perf.total_s = time.perf_counter() - start
        perf.extra["latency_ms"] = latency_summary(loop)
        return perf
    player = BundlePlayer(bundle)
    player.warm()  # before the clock starts: the first frame would wait ~1 s on the pipelines
    sink = output(bundle)
    perf.add("setup", time.perf_counter() - start)
    print(f"pdgs-play: live: lookahead {bundle.lookahead} frames ({1000 * bundle.lookahead / FPS:.0f} ms; phonemes "
          f"{bundle.phoneme_lookahead}), "
          f"phones {'aligned to the text' if text is not None else 'recognised'}, final "
          f"{1000 * phones.commit_delay_s:.0f} ms behind; waiting for speech", file=log)
    source = PcmSource(sys.stdin.buffer) if source_name == "-" else MicrophoneSource()

    def write(index, deform, pose, samples, torso=None):
        t0 = time.perf_counter()
        sink.write(player.frame(deform, pose, torso), samples)
        perf.add("render+encode", time.perf_counter() - t0)
        perf.frames += 1

    try:
        loop.run(source, write, max_seconds)
        sink.close()
    except BaseException:
        sink.abort()
        raise
    finally:
        source.close()
    perf.total_s = time.perf_counter() - start
    perf.extra["latency_ms"] = latency_summary(loop)
    return perf
