"""Latency of live playback: a speech file fed in real time (20 ms chunks, as a microphone delivers
them) through the live path of `pdgs-play --live`, per frame:

  after_last_input   from the last sample the frame depends on (frame t + lookahead's last feature
                     window) entering the pipeline to the frame leaving it: the phone recogniser's
                     commit delay and the compute
  behind_own_audio   from the frame's own audio (its last sample) to the frame leaving it: what a
                     viewer sees, the above plus the model's lookahead
  behind_schedule    from the moment the frame's audio ends in the speech's real-time schedule
                     (the first sample's arrival + (t + 1) x 40 ms) to the frame leaving it: the
                     same as behind_own_audio for live input; less with --ahead (a TTS)

and then the process's RSS at the start and the end, and the lag behind the schedule in the first
and the last minute (a backlog that grows shows there; memory that grows in the RSS).

    .venv/bin/python -P benchmarks/live.py BUNDLE [BUNDLE ...] [--speech F] [--seconds S] [--render]
        [--commit-delay S] [--text] [--ahead S]

With --text the speech's transcript (F with .txt) is sent with it and the phones are aligned to it
as the audio comes (the TTS case, pdgs.phonemes.text_live) instead of recognised; the phone
track's own delay (newest sample to the frame's token) is the first column either way. With
--ahead S the file is sent S seconds ahead of real time, as a TTS sends; the phones work on the
samples as they arrive and the frames are still paced, so up to S of the phone delay is hidden.

Without --render the frames stop at the motion (what a GPU renders in a few ms; lavapipe on this
CPU takes ~50-100 ms per 256 px frame and would measure the CPU renderer instead); with --render they
are rendered and composited as pdgs-play does. p50 / p95 / max in ms, with the lookahead's and the
commit delay's shares beside them."""

from __future__ import annotations

import argparse
import os
import queue
import sys
import threading
import time
from pathlib import Path

import numpy as np

from pdgs.timebase import FPS, SAMPLE_RATE

ROOT = Path(__file__).resolve().parents[1]
SHARED = Path(os.environ.get("PDGS_SHARED_DATA", ROOT.parent / "shared" / "data"))


class RealTimeFile:
    """A LiveLoop source: the samples of `audio` in 20 ms chunks at real-time pace (`ahead_s` ahead
    of it: a TTS that sends faster than it speaks), then None."""

    def __init__(self, audio: np.ndarray, chunk: int = 320, ahead_s: float = 0.0):
        self.queue: queue.Queue = queue.Queue()

        def run():
            t0 = time.perf_counter() - ahead_s
            for i in range(0, audio.size, chunk):
                self.queue.put(audio[i:i + chunk])
                time.sleep(max(0.0, t0 + (i + chunk) / SAMPLE_RATE - time.perf_counter()))
            self.queue.put(None)

        threading.Thread(target=run, daemon=True).start()


def rss_mb() -> float:
    """This process's resident memory now, MB (Linux /proc)."""
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    return float("nan")


def _stats(values_s) -> dict:
    v = np.array(values_s) * 1000
    return {"p50": float(np.percentile(v, 50)), "p95": float(np.percentile(v, 95)), "max": float(v.max())}


def measure(bundle_path: Path, audio: np.ndarray, render: bool, commit_delay: float | None, text: str | None = None,
            ahead_s: float = 0.0) -> dict:
    from pdgs.player.bundle import load_bundle
    from pdgs.player.live import LiveMotion, make_phones
    from pdgs.player.live_play import LiveLoop, latency_summary

    bundle = load_bundle(bundle_path)
    player = None
    if render:
        from pdgs.player.play import BundlePlayer
        player = BundlePlayer(bundle)
    phones = make_phones(commit_delay, text)
    loop = LiveLoop(LiveMotion(bundle, phones=phones, pose_mode="loop"))
    frames, schedule, rss_each_minute = [], [], []

    def write(index, deform, pose, samples, torso=None):
        if player is not None:
            player.frame(deform, pose, torso)
        frames.append(index)
        if index % (60 * FPS) == 0:
            rss_each_minute.append(rss_mb())
        # behind the speech's own schedule: its end of frame is due (index + 1) / 25 s after the start
        schedule.append(time.perf_counter() - loop.clock.start - (index + 1) / FPS)

    rss_start = rss_mb()
    t0 = time.perf_counter()
    loop.run(RealTimeFile(audio, ahead_s=ahead_s), write)
    wall = time.perf_counter() - t0
    out = latency_summary(loop)
    minute = 60 * FPS
    out.update(frames=len(frames), wall_s=wall, name=bundle_path.name, rss_start_mb=rss_start, rss_end_mb=rss_mb(),
               rss_each_minute_mb=rss_each_minute,
               phone_delay_ms=_stats(phones.delays_s), behind_schedule=_stats(schedule),
               first_minute=_stats(schedule[:minute]), last_minute=_stats(schedule[-minute:]))
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("bundles", nargs="+", type=Path)
    ap.add_argument("--speech", type=Path, default=SHARED / "speech" / "lj001_0001.flac")
    ap.add_argument("--seconds", type=float, default=None, help="use only the first S seconds")
    ap.add_argument("--render", action="store_true", help="render each frame (lavapipe here: slow)")
    ap.add_argument("--commit-delay", type=float, default=None,
                    help="the live phones' commit delay, s (default: the player's, 0.1 recognised / 0.2 text)")
    ap.add_argument("--text", action="store_true", help="send the speech's transcript (its .txt) with it: the "
                    "phones are aligned to the text as it comes (the TTS case) instead of recognised")
    ap.add_argument("--ahead", type=float, default=0.0, metavar="S",
                    help="send the speech S seconds ahead of real time (a TTS): the phones start on arrival")
    args = ap.parse_args(argv)
    from pdgs.features import load_audio

    audio = load_audio(args.speech)
    if args.seconds:
        audio = audio[:int(args.seconds * SAMPLE_RATE)]
    text = args.speech.with_suffix(".txt").read_text() if args.text else None
    print(f"live latency: {args.speech.name} ({audio.size / SAMPLE_RATE:.1f} s) fed in real time, 20 ms chunks, "
          f"{'rendered' if args.render else 'motion only'}, phones {'aligned to its text' if text else 'recognised'}"
          f", commit {'default' if args.commit_delay is None else f'{1000 * args.commit_delay:.0f} ms'}, "
          f"{os.cpu_count()} CPU cores", file=sys.stderr)
    print(f"{'bundle':<22} {'lookahead':>9} {'frames':>6}  {'phone track delay p50/p95/max':>30}  "
          f"{'after last input p50/p95/max':>30}  {'behind own audio p50/p95/max':>30}  "
          f"{'behind schedule p50/p95/max':>30}")
    def fmt(r, k):
        v = r.get(k)
        return f"{v['p50']:.0f} / {v['p95']:.0f} / {v['max']:.0f} ms" if v else "-"

    for b in args.bundles:
        r = measure(b, audio, args.render, args.commit_delay, text, args.ahead)
        print(f"{r['name']:<22} {r['lookahead_ms']:>6.0f} ms {r['frames']:>6}  {fmt(r, 'phone_delay_ms'):>30}  "
              f"{fmt(r, 'after_last_input'):>30}  {fmt(r, 'behind_own_audio'):>30}  {fmt(r, 'behind_schedule'):>30}")
        print(f"{'':<22} RSS {r['rss_start_mb']:.0f} MB at the start, {r['rss_end_mb']:.0f} MB at the end; behind "
              f"the schedule, first minute {fmt(r, 'first_minute')}, last minute {fmt(r, 'last_minute')}; "
              f"{r['wall_s']:.1f} s wall for {audio.size / SAMPLE_RATE:.1f} s of speech; RSS each minute "
              f"{' '.join(f'{m:.0f}' for m in r['rss_each_minute_mb'])} MB", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
