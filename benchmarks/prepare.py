"""Benchmark of the whole `pdgs-prepare` run in video frames per second, with the time of each stage,
and of the speech recognisers that give the words without a transcript.

    .venv/bin/python benchmarks/prepare.py [--video ../shared/data/video/hdtf_katiehill_8s.mp4] [--size 512]
    .venv/bin/python benchmarks/prepare.py --asr-only

Prints two tables: per stage its seconds, frames/s if it were alone, and its share of the total;
per recogniser (Whisper tiny.en, pocketsphinx) its seconds per second of speech, load time, peak
memory over a baseline process that only loaded the audio, and word error rate on the shared
speech with exact transcripts. Each recogniser runs in a fresh process of its own."""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

SHARED = Path(os.environ.get("PDGS_SHARED_DATA", Path(__file__).resolve().parents[2] / "shared" / "data"))
SPEECH = ["lj001_0001", "lj001_0002", "lj001_0003", "lj001_0004", "jfk_11s"]  # exact transcripts beside them


def _rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # Linux: KiB


def asr_child(backend: str) -> dict:
    """In a fresh process: load the audio (the baseline), then recognise every file with `backend`
    ("none": nothing, the baseline itself). Model load is timed on its own (a 0.1 s clip first)."""
    import numpy as np

    from pdgs.features import load_audio
    from pdgs.phonemes.asr import choose_asr, transcribe
    from pdgs.phonemes.wer import word_error_rate
    from pdgs.timebase import SAMPLE_RATE

    clips = [(load_audio(SHARED / "speech" / f"{n}.flac"), (SHARED / "speech" / f"{n}.txt").read_text())
             for n in SPEECH]
    out = {"baseline_mb": _rss_mb(), "speech_s": sum(a.size for a, _ in clips) / SAMPLE_RATE}
    if backend == "none":
        return out
    t0 = time.perf_counter()
    choice = choose_asr(backend)
    transcribe(np.zeros(1600, np.float32), choice)  # loads the model
    out["load_s"] = time.perf_counter() - t0
    errors = words = 0
    asr_s = 0.0
    for audio, text in clips:
        r = transcribe(audio, choice)
        asr_s += r.seconds
        e, n = word_error_rate(text, r.extra["text"])
        errors, words = errors + e, words + n
    out.update(asr_s=asr_s, errors=errors, words=words, peak_mb=_rss_mb())
    return out


def asr_table() -> None:
    if not all((SHARED / "speech" / f"{n}.flac").is_file() for n in SPEECH):
        print(f"ASR benchmark skipped: the shared speech is not in {SHARED / 'speech'}", file=sys.stderr)
        return
    res = {}
    for backend in ("none", "whisper", "pocketsphinx"):
        r = subprocess.run([sys.executable, "-P", __file__, "--asr-child", backend], capture_output=True, text=True)
        if r.returncode != 0:
            print(f"{backend}: failed: {r.stderr.strip().splitlines()[-1:]}", file=sys.stderr)
            continue
        res[backend] = json.loads(r.stdout.strip().splitlines()[-1])
    base = res["none"]["baseline_mb"]
    print(f"\nwords from speech: {len(SPEECH)} clips, {res['none']['speech_s']:.1f} s of speech, "
          f"{os.cpu_count()} CPU cores; baseline process (audio loaded) {base:.0f} MB")
    print(f"{'recogniser':<13} {'s per s':>8} {'load s':>7} {'peak MB':>8} {'+MB':>6} {'WER':>7}")
    for b in ("whisper", "pocketsphinx"):
        if b not in res:
            continue
        r = res[b]
        print(f"{b:<13} {r['asr_s'] / r['speech_s']:8.3f} {r['load_s']:7.2f} {r['peak_mb']:8.0f} "
              f"{r['peak_mb'] - base:6.0f} {r['errors'] / r['words']:6.1%}  ({r['errors']}/{r['words']} words)")
    if "whisper" in res and "pocketsphinx" in res:
        w, p = res["whisper"], res["pocketsphinx"]
        print(f"whisper / pocketsphinx time: {w['asr_s'] / p['asr_s']:.2f}x")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--video", default=str(SHARED / "video" / "hdtf_katiehill_8s.mp4"))
    p.add_argument("--audio", default=None)
    p.add_argument("--transcript", default=None)
    p.add_argument("--size", type=int, default=512)
    p.add_argument("--max-seconds", type=float, default=None)
    p.add_argument("--asr-only", action="store_true", help="only the speech recognisers' table")
    p.add_argument("--no-asr", action="store_true", help="without the speech recognisers' table")
    p.add_argument("--asr-child", help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.asr_child:
        print(json.dumps(asr_child(args.asr_child)))
        return 0
    if args.asr_only:
        asr_table()
        return 0
    if not Path(args.video).is_file():
        print(f"benchmark skipped: {args.video} not found", file=sys.stderr)
        return 0
    from pdgs.trainer.prepare.config import PrepareConfig
    from pdgs.trainer.prepare.pipeline import STAGE_NAMES, STAGES, prepare
    background = {s.name for s in STAGES if s.background}
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        prepare(args.video, Path(tmp) / "ds", PrepareConfig(size=args.size, max_seconds=args.max_seconds),
                audio=args.audio, transcript=args.transcript, progress=False, log=lambda m: None)
        total = time.perf_counter() - t0
        root = Path(tmp) / "ds"
        n = json.loads((root / "dataset.json").read_text())["n_frames"]
        secs = {s: json.loads((root / "stages" / f"{s}.json").read_text())["seconds"] for s in STAGE_NAMES}
    print(f"pdgs-prepare on {Path(args.video).name}: {n} frames at {args.size}x{args.size}, "
          f"{os.cpu_count()} CPU cores")
    print(f"{'stage':<10} {'seconds':>8} {'frames/s':>9} {'share':>6}  (share of the wall time)")
    for s in STAGE_NAMES:
        fps = n / secs[s] if secs[s] > 0 else float("inf")
        note = "  in a second process, beside the stages after it" if s in background else ""
        print(f"{s:<10} {secs[s]:8.2f} {fps:9.1f} {secs[s] / total:6.1%}{note}")
    serial = sum(v for k, v in secs.items() if k not in background)
    print(f"{'total':<10} {total:8.2f} {n / total:9.1f} {'100%':>6}  (wall; serial stages {serial:.2f} s)")
    print(f"dominant stage: {max(secs, key=secs.get)}")
    children = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
    print(f"peak RSS: {_rss_mb():.0f} MB in this process, {children:.0f} MB in the largest child "
          f"(the phonemes worker or ffmpeg); {n} frames")
    if not args.no_asr:
        asr_table()
    return 0


if __name__ == "__main__":
    sys.exit(main())
