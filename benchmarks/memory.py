"""Memory benchmark: the resident memory (RSS, /proc VmRSS) of long runs, per 100 frames.

    .venv/bin/python benchmarks/memory.py renderer [--frames 1000] [--size 256] [--gaussians 30000]
    .venv/bin/python benchmarks/memory.py play BUNDLE [--minutes 10] [--every 100]

renderer: GpuRenderer alone (a synthetic SH-degree-3 scene, a new camera every frame) in a child
process; the baseline is its RSS after 50 warm-up frames, each line the growth since then.
play: `pdgs-play BUNDLE --audio LONG.wav --out x.mp4` run in a child process through the command
line's own main(), on speech built by concatenating ../shared/data/speech (repeated to
--minutes; written to a temporary folder, never to the repository); each frame handed to the mp4
writer is counted, and the RSS printed every --every frames. The baseline is the RSS after the
first minute (frame 1500): the end must be within 10 %. Also printed: the peak RSS (VmHWM) of
the whole run, speech recognition and motion included, and the wall time.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

SPEECH = Path(__file__).resolve().parents[2] / "shared" / "data" / "speech"
FPS = 25
WARMUP = 50


def proc_status_mb(field: str = "VmRSS") -> float:
    """A /proc/self/status memory field (VmRSS: now, VmHWM: peak) in MB."""
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith(field + ":"):
                return int(line.split()[1]) / 1024.0
    raise RuntimeError(f"{field} not in /proc/self/status")


# -- renderer ----------------------------------------------------------------------------------

def renderer_child(frames: int, size: int, gaussians: int, every: int) -> None:
    from pdgs.camera import Camera, look_at
    from pdgs.gaussians import GaussianCloud
    from pdgs.player.gpu.renderer import GpuRenderer

    rng = np.random.default_rng(0)
    n = gaussians
    cloud = GaussianCloud(rng.normal(0, 0.25, (n, 3)), np.full((n, 3), -4.0), rng.normal(size=(n, 4)),
                          rng.normal(0, 1, n), rng.normal(0, 0.3, (n, 16, 3)))
    r = GpuRenderer()
    r.set_scene(cloud)
    base = None
    t0 = time.perf_counter()
    print(f"| frame | RSS MB | growth since frame {WARMUP} (MB) | s |\n|---|---|---|---|", flush=True)
    for t in range(WARMUP + frames):
        a = 0.02 * t
        cam = Camera(size, size, 1.2 * size, 1.2 * size, size / 2, size / 2,
                     look_at((2.5 * np.sin(a), 0.2, -2.5 * np.cos(a)), (0, 0, 0)))
        r.render(cam)
        if t + 1 == WARMUP:
            base = proc_status_mb()
            print(f"| {t + 1} | {base:.1f} | baseline | {time.perf_counter() - t0:.1f} |", flush=True)
        elif t + 1 > WARMUP and (t + 1 - WARMUP) % every == 0:
            now = proc_status_mb()
            print(f"| {t + 1} | {now:.1f} | {now - base:+.1f} | {time.perf_counter() - t0:.1f} |", flush=True)
    print(f"peak RSS {proc_status_mb('VmHWM'):.1f} MB; {n} Gaussians, {size}x{size}", flush=True)


# -- pdgs-play on a long input -----------------------------------------------------------------

def long_speech(path: Path, minutes: float) -> float:
    """Concatenate the shared speech files (16 kHz mono) until `minutes`; -> seconds written."""
    from pdgs.features import load_audio
    from pdgs.features.audio import write_wav16
    from pdgs.timebase import SAMPLE_RATE

    files = sorted(p for p in SPEECH.iterdir() if p.suffix in (".wav", ".flac"))
    if not files:
        raise SystemExit(f"no speech in {SPEECH}")
    pieces = [load_audio(p, sr=SAMPLE_RATE) for p in files]
    gap = np.zeros(SAMPLE_RATE // 2, np.float32)  # 0.5 s between clips
    want = int(minutes * 60 * SAMPLE_RATE)
    out, have, i = [], 0, 0
    while have < want:
        piece = np.concatenate([pieces[i % len(pieces)], gap])[: want - have]
        out.append(piece)
        have += piece.size
        i += 1
    write_wav16(path, np.concatenate(out))
    return have / SAMPLE_RATE


def play_child(bundle: str, audio: str, out: str, every: int) -> None:
    import threading

    from pdgs.player import output
    from pdgs.player.play import main

    samples: list[tuple[int, float, float]] = []  # (frames written, RSS MB, seconds)
    t0 = time.perf_counter()
    state = {"frames": 0, "peak_before_frames": 0.0, "running": True}

    def watch():  # RSS while there are no frames yet: speech recognition, motion model
        while state["running"] and state["frames"] == 0:
            state["peak_before_frames"] = max(state["peak_before_frames"], proc_status_mb())
            time.sleep(0.5)

    threading.Thread(target=watch, daemon=True).start()
    write = output.Mp4Output.write

    def counted(self, frame):
        write(self, frame)
        state["frames"] += 1
        if state["frames"] % every == 0:
            samples.append((state["frames"], proc_status_mb(), time.perf_counter() - t0))
            if state["frames"] % (10 * every) == 0:
                f, m, s = samples[-1]
                # a line of its own: the progress bar's last update has no newline
                print(f"\n  frame {f}: RSS {m:.1f} MB at {s:.0f} s", file=sys.stderr, flush=True)

    output.Mp4Output.write = counted
    code = main([bundle, "--audio", audio, "--out", out])
    state["running"] = False
    print(json.dumps({"code": code, "samples": samples, "peak_mb": proc_status_mb("VmHWM"),
                      "peak_before_frames_mb": state["peak_before_frames"],
                      "seconds": time.perf_counter() - t0}), flush=True)


def report_play(result: dict, seconds_of_speech: float, every: int) -> None:
    samples = result["samples"]
    print("| frames | RSS MB | s |\n|---|---|---|")
    for f, m, s in samples:
        print(f"| {f} | {m:.1f} | {s:.0f} |")
    minute = [m for f, m, _ in samples if f == 60 * FPS]
    if minute and samples:
        end = samples[-1][1]
        print(f"\nRSS after the first minute {minute[0]:.1f} MB, at the end {end:.1f} MB "
              f"({100 * (end - minute[0]) / minute[0]:+.1f} %; the bound is 10 %)")
    print(f"peak RSS {result['peak_mb']:.1f} MB (bound 1024); before the first frame "
          f"{result['peak_before_frames_mb']:.1f} MB; {seconds_of_speech:.0f} s of speech in "
          f"{result['seconds']:.0f} s; exit code {result['code']}")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="what", required=True)
    r = sub.add_parser("renderer")
    r.add_argument("--frames", type=int, default=1000)
    r.add_argument("--size", type=int, default=256)
    r.add_argument("--gaussians", type=int, default=30000)
    r.add_argument("--every", type=int, default=100)
    p = sub.add_parser("play")
    p.add_argument("bundle")
    p.add_argument("--minutes", type=float, default=10.0)
    p.add_argument("--every", type=int, default=100)
    p.add_argument("--keep", help="keep the mp4 here (default: a temporary folder)")
    for name in ("renderer-child", "play-child"):
        c = sub.add_parser(name)
        c.add_argument("args", nargs="*")
    a = ap.parse_args()
    if a.what == "renderer-child":
        renderer_child(*(int(x) for x in a.args))
        return 0
    if a.what == "play-child":
        play_child(a.args[0], a.args[1], a.args[2], int(a.args[3]))
        return 0
    me = [sys.executable, "-P", __file__]
    if a.what == "renderer":
        print(f"## GpuRenderer, {a.gaussians} Gaussians (SH degree 3), {a.size}x{a.size}, {a.frames} frames\n")
        return subprocess.run(me + ["renderer-child", "--", str(a.frames), str(a.size), str(a.gaussians),
                                    str(a.every)]).returncode
    with tempfile.TemporaryDirectory() as tmp:
        wav = Path(tmp) / "long.wav"
        seconds = long_speech(wav, a.minutes)
        out = a.keep or str(Path(tmp) / "x.mp4")
        print(f"## pdgs-play {a.bundle} --audio ({seconds:.0f} s of the shared speech, concatenated) "
              f"--out x.mp4\n", flush=True)
        proc = subprocess.Popen(me + ["play-child", "--", a.bundle, str(wav), out, str(a.every)],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        for line in proc.stderr:  # the child's warnings and RSS lines, without the progress bar
            for part in line.replace("\r", "\n").splitlines():
                if part.strip() and "frame/s" not in part and "s/frame" not in part and "XDG_RUNTIME_DIR" not in part:
                    print(part, file=sys.stderr, flush=True)
        proc.wait()
        proc.stdout = proc.stdout.read()
        lines = proc.stdout.strip().splitlines()
        if proc.returncode != 0 or not lines:
            print(proc.stdout)
            return proc.returncode or 1
        report_play(json.loads(lines[-1]), seconds, a.every)
    return 0


if __name__ == "__main__":
    sys.exit(main())
